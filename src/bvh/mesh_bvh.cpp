#include "bvh/mesh_bvh.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <cassert>
#include <utility>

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

// The packets of a leaf holding `prims` (their index triples in `tris`), from the mesh's current
// positions; returns their box, the same as mesh_prims_bounds.
Aabb gather_leaf(const TriangleMesh& mesh, std::span<const uint32_t> prims, const glm::uvec3* tris,
                 TrianglePacket* out) {
    Aabb box;
    for (size_t i = 0; i < prims.size(); ++i) {
        const glm::uvec3 t = tris[i];
        const glm::vec3 p0 = mesh.current[t.x], p1 = mesh.current[t.y], p2 = mesh.current[t.z];
        out[i / kPacketLanes].set(int(i % kPacketLanes), prims[i], p0, p1, p2);
        box.grow(triangle_box(p0, p1, p2));  // as mesh.triangle_bounds
    }
    return box;
}

// Gives every wide leaf slot its run of packets, in the order of the wide nodes, and fills them.
void lay_out_packets(MeshTraceTree& tree, const Bvh& bvh, const TriangleMesh& mesh) {
    resize_on_huge_pages(tree.leaf_tris, bvh.prims.size());
    std::vector<WideNode>& nodes = tree.wide.nodes;
    // Until it is rewritten here, a leaf slot's `first` is the binary leaf's, into bvh.prims.
    std::vector<uint32_t>& prims_first = tree.wide.rank_scratch;
    resize_on_huge_pages(prims_first, nodes.size() * kWidth);
    uint32_t packets = 0;
    for (size_t i = 0; i < nodes.size(); ++i)
        for (int k = 0; k < kWidth; ++k) {
            if (nodes[i].count[k] == 0) continue;
            prims_first[i * kWidth + k] = std::exchange(nodes[i].first[k], packets);
            packets += packets_for(nodes[i].count[k]);
        }
    resize_on_huge_pages(tree.packets, packets);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nodes.size(), 1024),
                      [&](const tbb::blocked_range<size_t>& r) {
                          for (size_t i = r.begin(); i < r.end(); ++i)
                              for (int k = 0; k < kWidth; ++k) {
                                  const uint32_t n = nodes[i].count[k];
                                  if (n == 0) continue;
                                  TrianglePacket* out = &tree.packets[nodes[i].first[k]];
                                  for (uint32_t j = 0; j < packets_for(n); ++j) out[j] = {};
                                  const uint32_t at = prims_first[i * kWidth + k];
                                  for (uint32_t j = at; j < at + n; ++j)
                                      tree.leaf_tris[j] = mesh.indices[bvh.prims[j]];
                                  gather_leaf(mesh, {&bvh.prims[at], n}, &tree.leaf_tris[at], out);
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
    lay_out_packets(tree, bvh, mesh);
}

// The reverse sweep meets leaves in decreasing order of their triangles, and its cost is the
// scattered vertex reads: asking for the vertices of the triangles just below a leaf's (the next
// leaf's) while it is gathered overlaps those misses. One leaf ahead measured best: W1 refit, 1
// and 2 threads, 22.4 and 11.6 ms without, 18.8 and 9.4 ms with 16 triangles ahead, 21.0 and 10.3
// with 32.
constexpr size_t kPrefetchTriangles = 16;

void refit_mesh_tree(Bvh& bvh, MeshTraceTree& tree, const TriangleMesh& mesh) {
    assert(tree.wide.slot_of.size() == bvh.nodes.size());
    WideBvh& wide = tree.wide;
    const uint32_t* all_prims = bvh.prims.data();
    const glm::uvec3* leaf_tris = tree.leaf_tris.data();
    refit_with_leaf_bounds(
        bvh,
        [&](std::span<const uint32_t> prims, size_t leaf) {
            const uint32_t s = wide.slot_of[leaf];  // every binary leaf is a wide slot
            const size_t at = size_t(prims.data() - all_prims);
            for (size_t j = at >= kPrefetchTriangles ? at - kPrefetchTriangles : 0; j < at; ++j)
                for (int k = 0; k < 3; ++k) detail::prefetch_lines(&mesh.current[leaf_tris[j][k]]);
            return gather_leaf(mesh, prims, &tree.leaf_tris[at],
                               &tree.packets[wide.nodes[s / kWidth].first[s % kWidth]]);
        },
        [&](size_t i, const Aabb& box) { update_slot(wide, i, box); });
    if (!bvh.empty()) wide.root_box = bvh.nodes[0].box();
}

}  // namespace dr
