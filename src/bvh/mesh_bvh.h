#pragma once
// A mesh's triangles as the primitives of a tree: build, refit and trace over current positions.
#include <vector>

#include "bvh/build.h"
#include "bvh/refit.h"
#include "bvh/traverse.h"
#include "bvh/wide.h"
#include "geom/mesh.h"
#include "geom/triangle.h"

namespace dr {

// Canonical boxes of every triangle at its current positions, computed in parallel.
std::vector<Aabb> triangle_boxes(const TriangleMesh& mesh);

inline Bvh build_bvh(const TriangleMesh& mesh, const BuildOptions& options = {}) {
    return build_bvh(triangle_boxes(mesh), options);
}

// The same tree, built into `bvh` with its storage and the workspace's reused: what a tree
// rebuilt every frame should call.
void rebuild_bvh(Bvh& bvh, const TriangleMesh& mesh, const BuildOptions& options,
                 BuildWorkspace& workspace);

inline Aabb mesh_prims_bounds(const TriangleMesh& mesh, std::span<const uint32_t> prims) {
    Aabb box;
    for (uint32_t p : prims) box.grow(mesh.triangle_bounds(p));
    return box;
}

inline void refit(Bvh& bvh, const TriangleMesh& mesh) {
    refit_with_leaf_bounds(
        bvh, [&](std::span<const uint32_t> prims) { return mesh_prims_bounds(mesh, prims); });
}

// A mesh's triangles as the primitives of a tree built over them.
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

// What rays walk: the wide tree of a mesh's binary tree, and each primitive's current vertices
// copied in leaf order, so that a leaf reads one contiguous run of memory rather than three
// scattered vertices per triangle through the index array.
struct MeshTraceTree {
    WideBvh wide;
    std::vector<glm::vec3> verts;  // 3 per slot of wide.prims: its triangle's current positions

    bool empty() const { return wide.empty(); }
};

// After a build of `bvh` over `mesh`: collapse it and gather the vertices.
MeshTraceTree make_trace_tree(const Bvh& bvh, const TriangleMesh& mesh);
// The same into `tree`, reusing its storage (for rebuilds during an animation).
void remake_trace_tree(MeshTraceTree& tree, const Bvh& bvh, const TriangleMesh& mesh);
// refit(bvh, mesh) with its trace tree (made from this bvh) in the same pass: each leaf gathers
// its triangles' vertices and bounds those, and each new box also goes to its wide slot. One pass
// over the mesh and the nodes rather than three.
void refit_mesh_tree(Bvh& bvh, MeshTraceTree& tree, const TriangleMesh& mesh);

// The triangle at `slot` of the trace tree.
inline bool intersect_slot(const MeshTraceTree& tree, const ShearedRay& sr, uint32_t slot,
                           float tmax, TriangleHit& out) {
    const glm::vec3* v = &tree.verts[size_t(slot) * 3];
    return intersect_triangle(sr, v[0], v[1], v[2], tmax, out);
}

inline Hit trace_closest(const MeshTraceTree& tree, const Ray& ray, TraceCounters& counters) {
    const ShearedRay sr(ray);
    Hit best;
    best.t = ray.tmax;
    closest_hit(
        tree.wide, ray, best,
        [&](uint32_t slot, Hit& h) {
            TriangleHit th;
            const uint32_t p = tree.wide.prims[slot];
            if (intersect_slot(tree, sr, slot, h.t, th) && closer(th.t, p, h))
                h = {th.t, p, th.u, th.v};
        },
        counters);
    if (!best.found()) best.t = std::numeric_limits<float>::infinity();
    return best;
}

inline bool trace_any(const MeshTraceTree& tree, const Ray& ray, TraceCounters& counters) {
    const ShearedRay sr(ray);
    return any_hit(
        tree.wide, ray,
        [&](uint32_t slot) {
            TriangleHit th;
            return intersect_slot(tree, sr, slot, ray.tmax, th);
        },
        counters);
}

}  // namespace dr
