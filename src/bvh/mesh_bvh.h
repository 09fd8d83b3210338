#pragma once
// A mesh's triangles as the primitives of a binary tree: build, refit and the scalar reference
// traces over current positions. What rays walk is derived from this tree (trace/).
#include <limits>
#include <span>
#include <vector>

#include "bvh/build.h"
#include "bvh/refit.h"
#include "bvh/traverse.h"
#include "geom/mesh.h"
#include "geom/triangle.h"
#include "trace/mesh_trace_tree.h"

namespace dr {

// Canonical boxes of every triangle at its current positions, computed in parallel.
std::vector<Aabb> triangle_boxes(const TriangleMesh& mesh);
// The same into `boxes`, resized to the triangle count (its storage reused, on huge pages).
void fill_triangle_boxes(const TriangleMesh& mesh, std::vector<Aabb>& boxes);

inline Bvh build_bvh(const TriangleMesh& mesh, const BuildOptions& options = {}) {
    return build_bvh(triangle_boxes(mesh), options);
}

// The same tree, built into `bvh` with its storage and the workspace's reused: what a tree
// rebuilt every frame should call. The builder reads each triangle's box from the mesh as it
// fills its references, so no array of boxes is made (but for lbvh, in the workspace).
void rebuild_bvh(Bvh& bvh, const TriangleMesh& mesh, const BuildOptions& options,
                 BuildWorkspace& workspace);

// A full rebuild of a mesh's binary tree and of the trace tree derived from it, with the trace
// tree's packets lending their memory to the build (lend_packet_memory): at its peak the rebuild
// holds little more than the two trees it ends with.
void rebuild_mesh_tree(Bvh& bvh, MeshTraceTree& trace, const TriangleMesh& mesh,
                       const BuildOptions& options, BuildWorkspace& workspace);

inline Aabb mesh_prims_bounds(const TriangleMesh& mesh, std::span<const uint32_t> prims) {
    Aabb box;
    for (uint32_t p : prims) box.grow(mesh.triangle_bounds(p));
    return box;
}

inline void refit(Bvh& bvh, const TriangleMesh& mesh) {
    refit_with_leaf_bounds(bvh, [&](std::span<const uint32_t> prims, size_t) {
        return mesh_prims_bounds(mesh, prims);
    });
}

// The scalar reference traces: a mesh's triangles as the primitives of a tree built over them.
inline Hit trace_closest(const Bvh& bvh, const TriangleMesh& mesh, const Ray& ray,
                         TraceCounters& counters) {
    const ShearedRay sr(ray);
    Hit best;
    best.t = ray.tmax;
    closest_hit(
        bvh, ray, best,
        [&](uint32_t p, Hit& h) {
            const glm::uvec3 t = mesh.indices[p];
            TriangleHit th;
            if (intersect_triangle(sr, mesh.current[t.x], mesh.current[t.y], mesh.current[t.z], h.t,
                                   th) &&
                closer(th.t, p, h))
                h = {th.t, p, th.u, th.v};
        },
        counters);
    if (!best.found()) best.t = std::numeric_limits<float>::infinity();
    return best;
}

inline bool trace_any(const Bvh& bvh, const TriangleMesh& mesh, const Ray& ray,
                      TraceCounters& counters) {
    const ShearedRay sr(ray);
    return any_hit(
        bvh, ray,
        [&](uint32_t p) {
            const glm::uvec3 t = mesh.indices[p];
            TriangleHit th;
            return intersect_triangle(sr, mesh.current[t.x], mesh.current[t.y], mesh.current[t.z],
                                      ray.tmax, th);
        },
        counters);
}

}  // namespace dr
