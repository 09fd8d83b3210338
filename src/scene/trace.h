#pragma once
// Rays against a whole scene: the top-level tree over instances, then each instance's mesh trace
// tree in object space. The object-space direction is not renormalised, so t means the same
// distance along the ray in every instance and hits compare directly.
#include <cstdint>
#include <glm/glm.hpp>

#include "geom/ray.h"
#include "scene/scene.h"
#include "trace/hit.h"
#include "trace/mesh_trace_tree.h"

namespace dr {

// A blurred mesh (MaintainedTree::blurred) is traced through its motion trace tree at each ray's
// time in [0, 1] across the shutter: `time`, or times[i] for ray i (no times: 0, the shutter's
// opening). Other meshes ignore the time.

// Every call below takes an optional `mesh_work` array, by mesh id, to which it adds the box and
// triangle tests spent inside each mesh's trace tree, for the auto policy's share of each tree
// (the top tree's are the rest of the counters' tests).

// Box and triangle tests of the counters of n rays.
inline uint64_t tests_of(const TraceCounters* c, int n = 1) {
    uint64_t sum = 0;
    for (int i = 0; i < n; ++i) sum += c[i].box_tests + c[i].tri_tests;
    return sum;
}

// The closest hit within ray.tmax (+inf t on a miss). With `normal`, a hit also gives its
// triangle's geometric normal in world space: the object-space one through the instance's
// normal_to_world (world space rather than the object space Embree's RTCHit::Ng is left in, since
// a shadow ray's offset needs it there). Not normalised; under a mirroring to_world it points
// against the world-space cross product of the triangle's edges.
SceneHit trace_scene(const Scene& scene, const Ray& ray, TraceCounters& counters,
                     glm::vec3* normal = nullptr, uint64_t* mesh_work = nullptr, float time = 0);

// trace_scene for the rays of a camera's neighbouring pixels: hits[i] (and normals[i], when
// normals is not null) as trace_scene(scene, rays[i]) gives it, work[i] the tests of ray i. They
// walk the top-level tree together, and each instance's mesh tree with the rays that reach it.
// Ties go to the same (instance, primitive) as there, whatever the order instances are met in.
void trace_scene_packet(const Scene& scene, const Ray* rays, int n, SceneHit* hits,
                        TraceCounters* work, glm::vec3* normals = nullptr,
                        uint64_t* mesh_work = nullptr, const float* times = nullptr);

// Whether anything blocks the ray within ray.tmax. With a cache (OccluderCache), each instance's
// mesh tree tests the cached leaf first when it is that tree's: a triangle of the instance's own
// mesh, so the answer stays exact. Blurred meshes do not use the cache.
bool occluded(const Scene& scene, const Ray& ray, TraceCounters& counters,
              OccluderCache* cache = nullptr, uint64_t* mesh_work = nullptr, float time = 0);

// occluded for shadow rays of neighbouring pixels: blocked[i] as occluded(scene, rays[i]) gives
// it, work[i] the tests of ray i. They walk the top-level tree together, and each instance's mesh
// tree with the rays that reach it and are not yet blocked.
void occluded_packet(const Scene& scene, const Ray* rays, int n, bool* blocked, TraceCounters* work,
                     OccluderCache* cache = nullptr, uint64_t* mesh_work = nullptr,
                     const float* times = nullptr);

}  // namespace dr
