#include "trace/mesh_trace_tree.h"

#include <immintrin.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <limits>
#include <memory>
#include <new>
#include <span>

#include "base/huge_pages.h"
#include "base/prefetch.h"
#include "bvh/refit.h"
#include "trace/sse_box.h"

namespace dr {

namespace {

using sse_box::grow_by_triangle;
using sse_box::load_point;

// The packets of a leaf holding `prims` (their index triples in `tris`), from the mesh's current
// positions; returns their box, the same as mesh_prims_bounds.
Aabb gather_leaf(const TriangleMesh& mesh, std::span<const uint32_t> prims, const glm::uvec3* tris,
                 TrianglePacket* out) {
    __m128 lo = _mm_set1_ps(std::numeric_limits<float>::infinity());
    __m128 hi = _mm_set1_ps(-std::numeric_limits<float>::infinity());
    for (size_t i = 0; i < prims.size(); ++i) {
        const glm::uvec3 t = tris[i];
        const glm::vec3 &p0 = mesh.current[t.x], &p1 = mesh.current[t.y], &p2 = mesh.current[t.z];
        out[i / kPacketLanes].set(int(i % kPacketLanes), prims[i], p0, p1, p2);
        grow_by_triangle(load_point(p0), load_point(p1), load_point(p2), lo, hi);
    }
    alignas(16) float l[4], h[4];
    _mm_store_ps(l, lo);
    _mm_store_ps(h, hi);
    return {{l[0], l[1], l[2]}, {h[0], h[1], h[2]}};
}

// How far ahead of the triangle being gathered its successors' memory is asked for: the cost of
// both the layout and the refit is scattered reads, of index triples and of vertices
// (docs/performance.md).
constexpr size_t kPrefetchTriangles = 16;

void prefetch_vertices(const TriangleMesh& mesh, const glm::uvec3* tris, size_t from, size_t to) {
    for (size_t j = from; j < to; ++j)
        for (int k = 0; k < 3; ++k) prefetch_lines(&mesh.current[tris[j][k]]);
}

// The packets of binary leaf `leaf`, as lines to be written. Always inlined, as is its caller:
// GCC finds a function of prefetches alone free of side effects and drops the calls to it.
[[gnu::always_inline]] inline void prefetch_packets_for_write(const MeshTraceTree& tree,
                                                              size_t leaf) {
    const uint32_t s = tree.wide.slot_of[leaf];
    const WideNode& w = tree.wide.nodes[s / kWidth];
    const char* p = reinterpret_cast<const char*>(&tree.packets[w.first[s % kWidth]]);
    const size_t bytes = packets_for(w.count[s % kWidth]) * sizeof(TrianglePacket);
    for (size_t line = 0; line < bytes; line += 64) __builtin_prefetch(p + line, 1, 3);
}

// The refit's reverse sweep visits next the first leaf below `leaf`: its packets are asked for,
// to be written, while this leaf is gathered (writing them is otherwise a cache miss per packet
// line). The scans from each leaf to the next one below it cover every node once: O(N) in all.
[[gnu::always_inline]] inline void prefetch_next_leaf_packets(const Bvh& bvh,
                                                              const MeshTraceTree& tree,
                                                              size_t leaf) {
    for (size_t j = leaf; j-- > 0;)
        if (bvh.nodes[j].is_leaf()) return prefetch_packets_for_write(tree, j);
}

// Gives every wide leaf slot its run of packets, in the order of the wide nodes, and fills them.
void lay_out_packets(MeshTraceTree& tree, const Bvh& bvh, const TriangleMesh& mesh) {
    const size_t prims = bvh.prims.size();
    renew_on_huge_pages(tree.leaf_tris, prims);
    tbb::parallel_for(
        tbb::blocked_range<size_t>(0, prims, 1 << 14), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t j = r.begin(); j < r.end(); ++j) {
                if (j + 4 * kPrefetchTriangles < prims)
                    prefetch_lines(&mesh.indices[bvh.prims[j + 4 * kPrefetchTriangles]]);
                tree.leaf_tris[j] = mesh.indices[bvh.prims[j]];
            }
        });
    std::vector<WideNode>& nodes = tree.wide.nodes;
    uint32_t packets = 0;
    for (WideNode& w : nodes)
        for (int k = 0; k < kWidth; ++k) {
            if (w.count[k] == 0) continue;
            w.first[k] = packets;
            packets += packets_for(w.count[k]);
        }
    renew_on_huge_pages(tree.packets, packets);
    // Binary leaves in node order meet their triangles in increasing order, so the next leaf's
    // vertices are the ones just past this leaf's.
    tbb::parallel_for(
        tbb::blocked_range<size_t>(0, bvh.nodes.size(), 1 << 12),
        [&](const tbb::blocked_range<size_t>& r) {
            for (size_t b = r.begin(); b < r.end(); ++b) {
                const Node& leaf = bvh.nodes[b];
                if (!leaf.is_leaf()) continue;
                const uint32_t s = tree.wide.slot_of[b];
                TrianglePacket* out = &tree.packets[nodes[s / kWidth].first[s % kWidth]];
                // New objects: the storage may have held a build's references since
                // (lend_packet_memory).
                for (uint32_t j = 0; j < packets_for(leaf.count); ++j)
                    new (&out[j]) TrianglePacket{};
                const size_t at = leaf.first, end = at + leaf.count;
                prefetch_vertices(mesh, tree.leaf_tris.data(), end,
                                  std::min(prims, end + kPrefetchTriangles));
                gather_leaf(mesh, {&bvh.prims[at], leaf.count}, &tree.leaf_tris[at], out);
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
    static std::atomic<uint64_t> last_id{0};
    collapse_into(bvh, tree.wide);
    lay_out_packets(tree, bvh, mesh);
    tree.id = last_id.fetch_add(1, std::memory_order_relaxed) + 1;
}

void lend_packet_memory(MeshTraceTree& tree, BuildWorkspace& workspace) {
    const size_t bytes = tree.packets.capacity() * sizeof(TrianglePacket);
    static_assert(alignof(TrianglePacket) % alignof(PrimRef) == 0);
    PrimRef* refs = reinterpret_cast<PrimRef*>(tree.packets.data());
    const size_t n = bytes / sizeof(PrimRef);
    // References, not packets, live there now; the packets are remade as new objects.
    std::uninitialized_default_construct_n(refs, n);
    workspace.lent = {std::launder(refs), n};
    tree.id = 0;
}

void refit_mesh_tree(Bvh& bvh, MeshTraceTree& tree, const TriangleMesh& mesh) {
    assert(tree.wide.slot_of.size() == bvh.nodes.size());
    WideBvh& wide = tree.wide;
    const uint32_t* all_prims = bvh.prims.data();
    const glm::uvec3* leaf_tris = tree.leaf_tris.data();
    refit_with_leaf_bounds(
        bvh,
        [&](std::span<const uint32_t> prims, size_t leaf) {
            const uint32_t s = wide.slot_of[leaf];  // every binary leaf is a wide slot
            // The reverse sweep meets leaves in decreasing order of their triangles.
            const size_t at = size_t(prims.data() - all_prims);
            prefetch_next_leaf_packets(bvh, tree, leaf);
            prefetch_vertices(mesh, leaf_tris,
                              at >= kPrefetchTriangles ? at - kPrefetchTriangles : 0, at);
            return gather_leaf(mesh, prims, &tree.leaf_tris[at],
                               &tree.packets[wide.nodes[s / kWidth].first[s % kWidth]]);
        },
        [&](size_t i, const Aabb& box) { update_slot(wide, i, box); });
    if (!bvh.empty()) wide.root_box = bvh.nodes[0].box();
}

}  // namespace dr
