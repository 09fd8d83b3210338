#include "trace/motion_trace_tree.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <immintrin.h>

#include <atomic>
#include <cassert>
#include <limits>
#include <span>
#include <string>

#include "base/prefetch.h"
#include "bvh/refit.h"
#include "geom/mesh.h"
#include "trace/sse_box.h"

namespace dr {

namespace {

Aabb step_triangle_box(const MotionMesh& mesh, const glm::uvec3& t, int step) {
    const std::vector<glm::vec3>& p = mesh.positions[size_t(step)];
    return triangle_box(p[t.x], p[t.y], p[t.z]);
}

using sse_box::grow_by_triangle;
using sse_box::load_point;

// How many triangles ahead of the one gathered their vertices are asked for, per step.
constexpr size_t kPrefetchTriangles = 16;

// A leaf's triangles at `step` into its packets (`out`, a packet's steps `steps` apart); returns
// their box at that step, the union of their canonical boxes as a build over that step makes it.
// The reverse sweep meets leaves in decreasing order of their triangles: the vertices of the
// triangles just before this leaf's are asked for meanwhile.
Aabb gather_leaf_step(const MotionMesh& mesh, std::span<const uint32_t> prims,
                      const glm::uvec3* tris, size_t at, int step, TrianglePacket* out) {
    const std::vector<glm::vec3>& p = mesh.positions[size_t(step)];
    const size_t steps = size_t(mesh.steps());
    for (size_t j = at >= kPrefetchTriangles ? at - kPrefetchTriangles : 0; j < at; ++j)
        for (int k = 0; k < 3; ++k) prefetch_lines(&p[tris[j][k]]);
    __m128 lo = _mm_set1_ps(std::numeric_limits<float>::infinity());
    __m128 hi = _mm_set1_ps(-std::numeric_limits<float>::infinity());
    for (size_t i = 0; i < prims.size(); ++i) {
        const glm::uvec3 t = tris[at + i];
        const glm::vec3 &p0 = p[t.x], &p1 = p[t.y], &p2 = p[t.z];
        out[(i / kPacketLanes) * steps].set(int(i % kPacketLanes), prims[i], p0, p1, p2);
        grow_by_triangle(load_point(p0), load_point(p1), load_point(p2), lo, hi);
    }
    alignas(16) float l[4], h[4];
    _mm_store_ps(l, lo);
    _mm_store_ps(h, hi);
    return {{l[0], l[1], l[2]}, {h[0], h[1], h[2]}};
}

// The packets, every step's, of the first leaf below `leaf`, which the reverse sweep visits next:
// asked for, to be written, while this leaf is gathered (writing them is otherwise a miss per
// line). The scans from each leaf to the next cover every node once.
[[gnu::always_inline]] inline void prefetch_next_leaf_packets(const Bvh& bvh,
                                                              const MotionTraceTree& tree,
                                                              size_t leaf) {
    for (size_t j = leaf; j-- > 0;) {
        if (!bvh.nodes[j].is_leaf()) continue;
        const uint32_t s = tree.wide.slot_of[j];
        const WideNode& w = tree.wide.nodes[s / kWidth];
        const char* p = reinterpret_cast<const char*>(tree.packet_at(w.first[s % kWidth], 0));
        const size_t bytes =
            packets_for(w.count[s % kWidth]) * size_t(tree.steps) * sizeof(TrianglePacket);
        for (size_t line = 0; line < bytes; line += 64) __builtin_prefetch(p + line, 1, 3);
        return;
    }
}

void set_step_slot(StepSlots& s, int k, const Aabb& box) {
    for (int a = 0; a < 3; ++a) {
        s.lo[a][k] = box.min[a];
        s.hi[a][k] = box.max[a];
    }
}

// Numbers every wide leaf slot's packets in the order of the wide nodes and sizes every array;
// the refit that follows fills them.
void lay_out(MotionTraceTree& tree, const Bvh& bvh, const MotionMesh& mesh) {
    const size_t steps = size_t(mesh.steps());
    tree.steps = mesh.steps();
    tree.leaf_tris.resize(bvh.prims.size());
    for (size_t j = 0; j < bvh.prims.size(); ++j) tree.leaf_tris[j] = mesh.indices[bvh.prims[j]];
    uint32_t packets = 0;
    for (WideNode& w : tree.wide.nodes)
        for (int k = 0; k < kWidth; ++k) {
            if (w.count[k] == 0) continue;
            w.first[k] = packets;
            packets += packets_for(w.count[k]);
        }
    tree.packets.assign(size_t(packets) * steps, TrianglePacket{});
    tree.node_steps.assign(bvh.nodes.size() * steps, Aabb{});
    // Every slot starts empty at every step, as the union rows of an unused slot are.
    StepSlots empty;
    for (int k = 0; k < kWidth; ++k) set_step_slot(empty, k, Aabb{});
    tree.step_slots.assign(tree.wide.nodes.size() * steps, empty);
}

}  // namespace

void check_motion_mesh(const MotionMesh& mesh) {
    if (mesh.steps() < 2)
        throw InputError("motion mesh: steps must be at least 2, got " +
                         std::to_string(mesh.steps()));
    const size_t vertices = mesh.positions[0].size();
    for (int s = 1; s < mesh.steps(); ++s)
        if (mesh.positions[size_t(s)].size() != vertices)
            throw InputError("motion mesh: step " + std::to_string(s) + " has " +
                             std::to_string(mesh.positions[size_t(s)].size()) +
                             " vertices, step 0 has " + std::to_string(vertices));
    for (size_t i = 0; i < mesh.indices.size(); ++i)
        for (int k = 0; k < 3; ++k)
            if (mesh.indices[i][k] >= vertices)
                throw InputError("motion mesh: triangle " + std::to_string(i) + " names vertex " +
                                 std::to_string(mesh.indices[i][k]) + " of " +
                                 std::to_string(vertices));
}

std::vector<Aabb> motion_triangle_boxes(const MotionMesh& mesh) {
    std::vector<Aabb> boxes(mesh.indices.size());
    tbb::parallel_for(tbb::blocked_range<size_t>(0, boxes.size(), 1 << 12),
                      [&](const tbb::blocked_range<size_t>& r) {
                          for (size_t i = r.begin(); i < r.end(); ++i) {
                              Aabb box;
                              for (int s = 0; s < mesh.steps(); ++s)
                                  box.grow(step_triangle_box(mesh, mesh.indices[i], s));
                              boxes[i] = box;
                          }
                      });
    return boxes;
}

void build_motion_tree(Bvh& bvh, MotionTraceTree& tree, const MotionMesh& mesh,
                       const BuildOptions& options, BuildWorkspace& workspace) {
    check_motion_mesh(mesh);
    const std::vector<Aabb> boxes = motion_triangle_boxes(mesh);
    build_bvh(boxes, options, workspace, bvh);
    remake_motion_tree(tree, bvh, mesh);
}

void remake_motion_tree(MotionTraceTree& tree, const Bvh& bvh, const MotionMesh& mesh) {
    static std::atomic<uint64_t> last_id{0};
    check_motion_mesh(mesh);
    collapse_into(bvh, tree.wide);
    lay_out(tree, bvh, mesh);
    // The refit computes every box exactly as the build did, and fills the packets; the binary
    // tree's boxes it writes back are the ones it already has.
    Bvh copy = bvh;
    refit_motion_tree(copy, tree, mesh);
    tree.id = last_id.fetch_add(1, std::memory_order_relaxed) + 1;
}

void refit_motion_tree(Bvh& bvh, MotionTraceTree& tree, const MotionMesh& mesh) {
    assert(tree.wide.slot_of.size() == bvh.nodes.size() && tree.steps == mesh.steps());
    WideBvh& wide = tree.wide;
    const int steps = tree.steps;
    const uint32_t* all_prims = bvh.prims.data();
    Aabb* node_steps = tree.node_steps.data();
    refit_with_leaf_bounds(
        bvh,
        [&](std::span<const uint32_t> prims, size_t leaf) {
            const uint32_t s = wide.slot_of[leaf];  // every binary leaf is a wide slot
            const size_t at = size_t(prims.data() - all_prims);
            TrianglePacket* out =
                &tree.packets[size_t(wide.nodes[s / kWidth].first[s % kWidth]) * size_t(steps)];
            prefetch_next_leaf_packets(bvh, tree, leaf);
            Aabb box;
            for (int step = 0; step < steps; ++step) {
                const Aabb b =
                    gather_leaf_step(mesh, prims, tree.leaf_tris.data(), at, step, out + step);
                node_steps[leaf * size_t(steps) + size_t(step)] = b;
                box.grow(b);
            }
            return box;
        },
        [&](size_t i, const Aabb& box) {
            const Node& n = bvh.nodes[i];
            Aabb* mine = node_steps + i * size_t(steps);
            if (!n.is_leaf()) {
                const Aabb* left = node_steps + size_t(n.first) * size_t(steps);
                const Aabb* right = left + steps;
                for (int step = 0; step < steps; ++step) {
                    mine[step] = left[step];
                    mine[step].grow(right[step]);
                }
            }
            const uint32_t s = wide.slot_of[i];
            if (s == kNoSource) return;
            set_slot_box(wide.nodes[s / kWidth], int(s % kWidth), box);
            for (int step = 0; step < steps; ++step)
                set_step_slot(tree.step_slots[size_t(s / kWidth) * size_t(steps) + size_t(step)],
                              int(s % kWidth), mine[step]);
        });
    if (!bvh.empty()) wide.root_box = bvh.nodes[0].box();
}

Aabb step_box_of_node(const MotionTraceTree& tree, const Bvh&, uint32_t binary_node, int step) {
    return tree.node_steps[size_t(binary_node) * size_t(tree.steps) + size_t(step)];
}

}  // namespace dr
