#include "scene/trace.h"

#include <algorithm>

#include "bvh/traverse.h"
#include "trace/kernels.h"
#include "trace/trace.h"

namespace dr {

namespace {

Ray to_object(const Instance& inst, const Ray& r) {
    Ray local = r;
    local.origin = glm::vec3(inst.to_object * glm::vec4(r.origin, 1.f));
    local.dir = glm::vec3(inst.to_object * glm::vec4(r.dir, 0.f));
    return local;
}

const MaintainedTree& tree_of(const Scene& scene, uint32_t inst) {
    return scene.meshes[scene.instances[inst].mesh].tree;
}

// Adds `tests` to instance inst's mesh in mesh_work, if there is one.
void add_mesh_work(const Scene& scene, uint32_t inst, uint64_t tests, uint64_t* mesh_work) {
    if (mesh_work) mesh_work[scene.instances[inst].mesh] += tests;
}

// A hit's world-space geometric normal, when asked for (trace_scene); a blurred mesh's at the
// ray's time.
void world_normal(const Scene& scene, const SceneHit& h, const HitLane& at, float time,
                  glm::vec3* normal) {
    if (!h.found() || !normal) return;
    const MaintainedTree& tree = tree_of(scene, h.inst);
    const glm::vec3 n = tree.blurred() ? motion_normal(tree.motion(), at, time)
                                       : at.packet->geometric_normal(at.lane);
    *normal = scene.instances[h.inst].normal_to_world * n;
}

// The rays of a packet, a lane each, walking the binary top-level tree together: a node is
// visited for the lanes whose own slab test (traverse.h's) enters it within tmax_of(lane), and
// on_instance(instance, lanes) is called for each instance of a leaf reached, with the lanes
// still live(). Nearest: the nearer child (by its entry for the lowest lane that enters both)
// first, and a popped node kept only for the lanes whose bound has not moved before its entry,
// as closest_hit walks for one ray. Each lane counts its box and instance tests as closest_hit
// and any_hit count them.
template <bool Nearest, class TmaxOf, class Live, class OnInstance>
void walk_top(const Bvh& top, const Ray* rays, int lanes, TmaxOf&& tmax_of, Live&& live,
              OnInstance&& on_instance, TraceCounters* work) {
    if (top.empty()) return;
    struct Entry {
        uint32_t node;
        int lanes;
        float entry[kRaysPerPacket];
    };
    BoxRay br[kRaysPerPacket];
    for (int m = lanes; m != 0; m &= m - 1)
        br[__builtin_ctz(unsigned(m))] = BoxRay(rays[__builtin_ctz(unsigned(m))]);
    // The lanes of `from` that enter node b, with their entries.
    auto enter = [&](uint32_t b, int from, float* entry) {
        int in = 0;
        for (int m = from; m != 0; m &= m - 1) {
            const int i = __builtin_ctz(unsigned(m));
            ++work[i].box_tests;
            in |= int(slab_test(top.nodes[b], br[i], tmax_of(i), entry[i])) << i;
        }
        return in;
    };
    Entry stack[kTraversalStack];
    int depth = 0;
    Entry cur{0, 0, {}};
    cur.lanes = enter(0, lanes, cur.entry);
    for (;;) {
        const Node& node = top.nodes[cur.node];
        if (cur.lanes != 0 && node.is_leaf()) {
            for (uint32_t k = 0; k < node.count; ++k) {
                const int open = cur.lanes & live();
                for (int m = open; m != 0; m &= m - 1) ++work[__builtin_ctz(unsigned(m))].tri_tests;
                if (open != 0) on_instance(top.prims[node.first + k], open);
            }
        } else if (cur.lanes != 0) {
            // Both children for the lanes here; the nearer first, the other pushed.
            Entry a{node.first, 0, {}}, b{node.first + 1, 0, {}};
            a.lanes = enter(a.node, cur.lanes, a.entry);
            b.lanes = enter(b.node, cur.lanes, b.entry);
            const int both = a.lanes & b.lanes;
            if (Nearest && both != 0) {
                const int k = __builtin_ctz(unsigned(both));
                if (b.entry[k] < a.entry[k]) std::swap(a, b);
            }
            if (a.lanes == 0) std::swap(a, b);
            if (b.lanes != 0) stack[depth++] = b;
            if (a.lanes != 0) {
                cur = a;
                continue;
            }
        }
        // Pop a node that some live lane still enters within its bound.
        for (cur.lanes = 0; cur.lanes == 0;) {
            if (depth == 0) return;
            cur = stack[--depth];
            cur.lanes &= live();
            if (Nearest)
                for (int m = cur.lanes; m != 0; m &= m - 1) {
                    const int i = __builtin_ctz(unsigned(m));
                    if (!(cur.entry[i] <= widen(tmax_of(i)))) cur.lanes &= ~(1 << i);
                }
        }
    }
}

// The rays of `lanes` in instance `inst`'s object space, packed: local[j] is ray of[j]'s.
int gather(const Instance& inst, const Ray* rays, int lanes, Ray* local, int* of) {
    int k = 0;
    for (int m = lanes; m != 0; m &= m - 1) {
        of[k] = __builtin_ctz(unsigned(m));
        local[k] = to_object(inst, rays[of[k]]);
        ++k;
    }
    return k;
}

// trace_scene_packet for at most kRaysPerPacket rays.
void closest_packet(const Scene& scene, const Ray* rays, const float* times, int n, SceneHit* hits,
                    HitLane* at, TraceCounters* work, uint64_t* mesh_work) {
    auto on_instance = [&](uint32_t inst, int lanes) {
        Ray local[kRaysPerPacket];
        int of[kRaysPerPacket];
        SceneHit best[kRaysPerPacket];
        HitLane where[kRaysPerPacket];
        TraceCounters tests[kRaysPerPacket];
        float time[kRaysPerPacket];
        const int k = gather(scene.instances[inst], rays, lanes, local, of);
        for (int j = 0; j < k; ++j) {
            best[j] = hits[of[j]];
            where[j] = at[of[j]];
            time[j] = times ? times[of[j]] : 0.f;
        }
        const MaintainedTree& tree = tree_of(scene, inst);
        if (tree.blurred())
            kernels().closest_packet_at(tree.motion(), local, time, k, inst, best, where, tests);
        else
            kernels().closest_packet(tree.trace(), local, k, inst, best, where, tests);
        add_mesh_work(scene, inst, tests_of(tests, k), mesh_work);
        for (int j = 0; j < k; ++j) {
            hits[of[j]] = best[j];
            at[of[j]] = where[j];
            work[of[j]] += tests[j];
        }
    };
    walk_top<true>(
        scene.top.bvh(), rays, (1 << n) - 1, [&](int i) { return hits[i].t; }, [] { return ~0; },
        on_instance, work);
}

// occluded_packet for at most kRaysPerPacket rays.
void any_packet(const Scene& scene, const Ray* rays, const float* times, int n, bool* blocked,
                TraceCounters* work, OccluderCache* cache, uint64_t* mesh_work) {
    int open = (1 << n) - 1;
    auto on_instance = [&](uint32_t inst, int lanes) {
        Ray local[kRaysPerPacket];
        int of[kRaysPerPacket];
        bool hit[kRaysPerPacket];
        TraceCounters tests[kRaysPerPacket];
        const int k = gather(scene.instances[inst], rays, lanes, local, of);
        const MaintainedTree& tree = tree_of(scene, inst);
        if (tree.blurred()) {
            float time[kRaysPerPacket];
            for (int j = 0; j < k; ++j) time[j] = times ? times[of[j]] : 0.f;
            kernels().any_packet_at(tree.motion(), local, time, k, hit, tests);
        } else {
            kernels().any_packet(tree.trace(), local, k, hit, tests, cache);
        }
        add_mesh_work(scene, inst, tests_of(tests, k), mesh_work);
        for (int j = 0; j < k; ++j) {
            work[of[j]] += tests[j];
            if (hit[j]) open &= ~(1 << of[j]);
        }
    };
    walk_top<false>(
        scene.top.bvh(), rays, open, [&](int i) { return rays[i].tmax; }, [&] { return open; },
        on_instance, work);
    for (int i = 0; i < n; ++i) blocked[i] = !(open >> i & 1);
}

}  // namespace

SceneHit trace_scene(const Scene& scene, const Ray& ray, TraceCounters& counters, glm::vec3* normal,
                     uint64_t* mesh_work, float time) {
    SceneHit best;
    best.t = ray.tmax;
    HitLane at{};
    closest_hit(
        scene.top.bvh(), ray, best,
        [&](uint32_t i, SceneHit& h) {
            const uint64_t before = tests_of(&counters);
            const MaintainedTree& tree = tree_of(scene, i);
            const Ray local = to_object(scene.instances[i], ray);
            if (tree.blurred())
                kernels().closest_at(tree.motion(), local, time, i, h, at, counters);
            else
                kernels().closest(tree.trace(), local, i, h, at, counters);
            add_mesh_work(scene, i, tests_of(&counters) - before, mesh_work);
        },
        counters);
    if (!best.found()) best.t = std::numeric_limits<float>::infinity();
    world_normal(scene, best, at, time, normal);
    return best;
}

void trace_scene_packet(const Scene& scene, const Ray* rays, int n, SceneHit* hits,
                        TraceCounters* work, glm::vec3* normals, uint64_t* mesh_work,
                        const float* times) {
    for (int at = 0; at < n; at += kRaysPerPacket) {
        const int m = std::min(kRaysPerPacket, n - at);
        HitLane where[kRaysPerPacket] = {};
        for (int i = 0; i < m; ++i) {
            hits[at + i] = SceneHit{};
            hits[at + i].t = rays[at + i].tmax;
        }
        closest_packet(scene, rays + at, times ? times + at : nullptr, m, hits + at, where,
                       work + at, mesh_work);
        for (int i = 0; i < m; ++i) {
            SceneHit& h = hits[at + i];
            if (!h.found()) h.t = std::numeric_limits<float>::infinity();
            world_normal(scene, h, where[i], times ? times[at + i] : 0.f,
                         normals ? normals + at + i : nullptr);
        }
    }
}

bool occluded(const Scene& scene, const Ray& ray, TraceCounters& counters, OccluderCache* cache,
              uint64_t* mesh_work, float time) {
    return any_hit(
        scene.top.bvh(), ray,
        [&](uint32_t i) {
            const uint64_t before = tests_of(&counters);
            const MaintainedTree& tree = tree_of(scene, i);
            const Ray local = to_object(scene.instances[i], ray);
            const bool hit = tree.blurred() ? kernels().any_at(tree.motion(), local, time, counters)
                                            : kernels().any(tree.trace(), local, counters, cache);
            add_mesh_work(scene, i, tests_of(&counters) - before, mesh_work);
            return hit;
        },
        counters);
}

void occluded_packet(const Scene& scene, const Ray* rays, int n, bool* blocked, TraceCounters* work,
                     OccluderCache* cache, uint64_t* mesh_work, const float* times) {
    for (int at = 0; at < n; at += kRaysPerPacket)
        any_packet(scene, rays + at, times ? times + at : nullptr, std::min(kRaysPerPacket, n - at),
                   blocked + at, work + at, cache, mesh_work);
}

}  // namespace dr
