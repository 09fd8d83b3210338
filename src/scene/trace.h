#pragma once
// Rays against a whole scene: the top-level tree over instances, then each instance's mesh trace
// tree (the wide tree derived from its binary one) in object space. The object-space direction is
// not renormalised, so t means the same distance along the ray in every instance and hits compare
// directly.
#include <algorithm>

#include "bvh/mesh_bvh.h"
#include "bvh/ray_packet.h"
#include "bvh/traverse.h"
#include "scene/scene.h"

namespace dr {

struct SceneHit {
    float t = std::numeric_limits<float>::infinity();
    uint32_t inst = kNoHit;
    uint32_t prim = kNoHit;
    float u = 0, v = 0;
    bool found() const { return prim != kNoHit; }
};

// Box and triangle tests of the counters of n rays. With a `mesh_work` array (by mesh id), the
// calls below add to it the tests spent inside each mesh's trace tree, for the auto policy's
// share of each tree; the top tree's are the rest.
inline uint64_t tests_of(const TraceCounters* c, int n = 1) {
    uint64_t sum = 0;
    for (int i = 0; i < n; ++i) sum += c[i].box_tests + c[i].tri_tests;
    return sum;
}

// Ties at equal t go to the lower (instance, primitive): images never depend on tree shape.
inline bool closer(float t, uint32_t inst, uint32_t prim, const SceneHit& best) {
    return t < best.t ||
           (t == best.t && (inst < best.inst || (inst == best.inst && prim < best.prim)));
}

inline Ray to_object(const Instance& inst, const Ray& r) {
    Ray local = r;
    local.origin = glm::vec3(inst.to_object * glm::vec4(r.origin, 1.f));
    local.dir = glm::vec3(inst.to_object * glm::vec4(r.dir, 0.f));
    return local;
}

// Keeps a triangle hit of instance `inst` in `h` if it is closer, and where it lies in `at`.
inline void take_closer(uint32_t inst, const TrianglePacket& q, int lane, const TriangleHit& th,
                        SceneHit& h, HitLane& at) {
    const uint32_t p = q.prim[lane];
    if (!closer(th.t, inst, p, h)) return;
    h = {th.t, inst, p, th.u, th.v};
    at = {&q, lane};
}

// A scene hit once its walks are done: a miss's t becomes +inf, and a hit gives its triangle's
// geometric normal in world space when `normal` is not null: the object-space one
// (TrianglePacket::geometric_normal) through the instance's normal_to_world. World space rather
// than the object space Embree's RTCHit::Ng is left in for instances, since a shadow ray's offset
// needs it there. Not normalised; under a mirroring to_world it points against the world-space
// cross product of the triangle's edges.
inline void finish_scene_hit(const Scene& scene, SceneHit& h, const HitLane& at,
                             glm::vec3* normal) {
    if (!h.found())
        h.t = std::numeric_limits<float>::infinity();
    else if (normal)
        *normal = scene.instances[h.inst].normal_to_world * at.packet->geometric_normal(at.lane);
}

inline SceneHit trace_scene(const Scene& scene, const Ray& ray, TraceCounters& counters,
                            glm::vec3* normal = nullptr, uint64_t* mesh_work = nullptr) {
    SceneHit best;
    best.t = ray.tmax;
    HitLane at;
    closest_hit(
        scene.top.bvh(), ray, best,
        [&](uint32_t i, SceneHit& h) {
            const Instance& inst = scene.instances[i];
            const MeshObject& obj = scene.meshes[inst.mesh];
            const uint64_t before = tests_of(&counters);
            closest_hit(
                obj.tree.trace(), to_object(inst, ray), h,
                [&](const TrianglePacket& q, int lane, const TriangleHit& th, SceneHit& hh) {
                    take_closer(i, q, lane, th, hh, at);
                },
                counters);
            if (mesh_work) mesh_work[inst.mesh] += tests_of(&counters) - before;
        },
        counters);
    finish_scene_hit(scene, best, at, normal);
    return best;
}

// Scenes of at most this many instances trace a packet by walking each instance's mesh tree in
// turn, whose root box test drops at once the rays that miss it; larger scenes trace packets ray
// by ray through the top-level tree.
inline constexpr size_t kPacketInstances = 8;

// trace_scene for the rays of a camera's neighbouring pixels (ray_packet.h): hits[i] (and
// normals[i], when normals is not null) as trace_scene(scene, rays[i]) gives it, work[i] the
// tests of ray i. Ties go to the same (instance, primitive) as there, whatever the order in which
// instances are walked.
inline void trace_scene_packet(const Scene& scene, const Ray* rays, int n, SceneHit* hits,
                               TraceCounters* work, glm::vec3* normals = nullptr,
                               uint64_t* mesh_work = nullptr) {
    if (scene.instances.size() > kPacketInstances) {
        for (int i = 0; i < n; ++i)
            hits[i] =
                trace_scene(scene, rays[i], work[i], normals ? normals + i : nullptr, mesh_work);
        return;
    }
    for (int at = 0; at < n; at += kRaysPerPacket) {
        const int m = std::min(kRaysPerPacket, n - at);
        HitLane where[kRaysPerPacket];
        for (int i = 0; i < m; ++i) {
            hits[at + i] = SceneHit{};
            hits[at + i].t = rays[at + i].tmax;
        }
        for (uint32_t k = 0; k < scene.instances.size(); ++k) {
            const Instance& inst = scene.instances[k];
            Ray local[kRaysPerPacket];
            for (int i = 0; i < m; ++i) local[i] = to_object(inst, rays[at + i]);
            const uint64_t before = mesh_work ? tests_of(work + at, m) : 0;
            closest_hit_packet(
                scene.meshes[inst.mesh].tree.trace(), local, m, hits + at,
                [&](int i, const TrianglePacket& q, int lane, const TriangleHit& th, SceneHit& h) {
                    take_closer(k, q, lane, th, h, where[i]);
                },
                work + at);
            if (mesh_work) mesh_work[inst.mesh] += tests_of(work + at, m) - before;
        }
        for (int i = 0; i < m; ++i)
            finish_scene_hit(scene, hits[at + i], where[i], normals ? normals + at + i : nullptr);
    }
}

// With a cache (mesh_bvh.h), each instance's mesh tree tests the cached leaf first when it is
// that tree's: a triangle of the instance's own mesh, so the answer stays exact.
inline bool occluded(const Scene& scene, const Ray& ray, TraceCounters& counters,
                     OccluderCache* cache = nullptr, uint64_t* mesh_work = nullptr) {
    return any_hit(
        scene.top.bvh(), ray,
        [&](uint32_t i) {
            const Instance& inst = scene.instances[i];
            const MeshObject& obj = scene.meshes[inst.mesh];
            const uint64_t before = tests_of(&counters);
            const bool hit = any_hit(obj.tree.trace(), to_object(inst, ray), counters, cache);
            if (mesh_work) mesh_work[inst.mesh] += tests_of(&counters) - before;
            return hit;
        },
        counters);
}

// occluded for shadow rays of neighbouring pixels (ray_packet.h): blocked[i] as occluded(scene,
// rays[i]) gives it, work[i] the tests of ray i. Scenes of up to kPacketInstances instances walk
// each instance's mesh tree in turn with the rays not yet blocked; larger ones go ray by ray.
inline void occluded_packet(const Scene& scene, const Ray* rays, int n, bool* blocked,
                            TraceCounters* work, OccluderCache* cache = nullptr,
                            uint64_t* mesh_work = nullptr) {
    if (scene.instances.size() > kPacketInstances) {
        for (int i = 0; i < n; ++i)
            blocked[i] = occluded(scene, rays[i], work[i], cache, mesh_work);
        return;
    }
    for (int at = 0; at < n; at += kRaysPerPacket) {
        const int m = std::min(kRaysPerPacket, n - at);
        for (int i = 0; i < m; ++i) blocked[at + i] = false;
        for (const Instance& inst : scene.instances) {
            Ray local[kRaysPerPacket];
            int ray_of[kRaysPerPacket], open = 0;
            for (int i = 0; i < m; ++i)
                if (!blocked[at + i]) {
                    ray_of[open] = at + i;
                    local[open++] = to_object(inst, rays[at + i]);
                }
            if (open == 0) break;
            bool hit[kRaysPerPacket];
            TraceCounters tests[kRaysPerPacket];
            any_hit_packet(scene.meshes[inst.mesh].tree.trace(), local, open, hit, tests, cache);
            if (mesh_work) mesh_work[inst.mesh] += tests_of(tests, open);
            for (int j = 0; j < open; ++j) {
                blocked[ray_of[j]] = hit[j];
                work[ray_of[j]] += tests[j];
            }
        }
    }
}

}  // namespace dr
