#include "bvh/mesh_bvh.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <cassert>

#include "base/huge_pages.h"

namespace dr {

namespace {

void fill_triangle_boxes(const TriangleMesh& mesh, std::vector<Aabb>& boxes) {
    tbb::parallel_for(size_t(0), boxes.size(),
                      [&](size_t i) { boxes[i] = mesh.triangle_bounds(uint32_t(i)); });
}

}  // namespace

std::vector<Aabb> triangle_boxes(const TriangleMesh& mesh) {
    std::vector<Aabb> boxes(mesh.triangle_count());
    fill_triangle_boxes(mesh, boxes);
    return boxes;
}

void rebuild_bvh(Bvh& bvh, const TriangleMesh& mesh, const BuildOptions& options,
                 BuildWorkspace& workspace) {
    resize_on_huge_pages(workspace.boxes, mesh.triangle_count());
    fill_triangle_boxes(mesh, workspace.boxes);
    build_bvh(workspace.boxes, options, workspace, bvh);
}

namespace {

void gather_vertices(MeshTraceTree& tree, const TriangleMesh& mesh) {
    const std::vector<uint32_t>& prims = tree.wide.prims;
    tree.verts.resize(prims.size() * 3);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, prims.size(), 8192),
                      [&](const tbb::blocked_range<size_t>& r) {
                          for (size_t i = r.begin(); i < r.end(); ++i) {
                              const glm::uvec3 t = mesh.indices[prims[i]];
                              tree.verts[3 * i + 0] = mesh.current[t.x];
                              tree.verts[3 * i + 1] = mesh.current[t.y];
                              tree.verts[3 * i + 2] = mesh.current[t.z];
                          }
                      });
}

}  // namespace

MeshTraceTree make_trace_tree(const Bvh& bvh, const TriangleMesh& mesh) {
    MeshTraceTree tree;
    remake_trace_tree(tree, bvh, mesh);
    return tree;
}

void remake_trace_tree(MeshTraceTree& tree, const Bvh& bvh, const TriangleMesh& mesh) {
    collapse_into(bvh, tree.wide);
    gather_vertices(tree, mesh);
}

void refit_mesh_tree(Bvh& bvh, MeshTraceTree& tree, const TriangleMesh& mesh) {
    assert(tree.verts.size() == 3 * bvh.prims.size() &&
           tree.wide.slot_of.size() == bvh.nodes.size());
    const uint32_t* all_prims = bvh.prims.data();
    glm::vec3* verts = tree.verts.data();
    refit_with_leaf_bounds(
        bvh,
        [&](std::span<const uint32_t> prims) {
            glm::vec3* v = verts + 3 * size_t(prims.data() - all_prims);
            Aabb box;
            for (uint32_t p : prims) {
                const glm::uvec3 t = mesh.indices[p];
                v[0] = mesh.current[t.x];
                v[1] = mesh.current[t.y];
                v[2] = mesh.current[t.z];
                box.grow(triangle_box(v[0], v[1], v[2]));  // as mesh.triangle_bounds(p)
                v += 3;
            }
            return box;
        },
        [&](size_t i, const Aabb& box) { update_slot(tree.wide, i, box); });
    if (!bvh.empty()) tree.wide.root_box = bvh.nodes[0].box();
}

}  // namespace dr
