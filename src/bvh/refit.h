#pragma once
// Refit: recompute every box from current primitive positions, keeping the tree's shape. Children
// come after their parents, so one reverse sweep refits bottom-up: O(N), no recursion and no
// memory allocated. The builder also lays every node's descendants out in one contiguous range
// after it, so the subtrees a few levels down are swept in parallel, then the levels above them.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cassert>
#include <span>

#include "bvh/bvh.h"

namespace dr {

namespace refit_detail {

// Subtrees at this depth are the parallel tasks: up to 64, enough to balance a few threads
// over subtrees of uneven size.
constexpr int kTaskDepth = 6;
constexpr size_t kTopNodes = (size_t(1) << (kTaskDepth + 1)) - 1;
// Below this many nodes one thread sweeps the whole tree.
constexpr size_t kParallelNodes = size_t(1) << 15;

// A node's box from its primitives (a leaf) or its two children (already refit), also handed to
// on_box(i, box).
template <class LeafBounds, class OnBox>
void refit_node(Node* nodes, const uint32_t* prims, size_t i, LeafBounds& leaf_bounds,
                OnBox& on_box) {
    Node& node = nodes[i];
    Aabb box;
    if (node.is_leaf()) {
        box = leaf_bounds(std::span<const uint32_t>(prims + node.first, node.count), i);
    } else {
        box = nodes[node.first].box();
        box.grow(nodes[node.first + 1].box());
    }
    node.set_box(box);
    on_box(i, box);
}

// Refits nodes [lo, hi) bottom-up, leaves and interior in one pass. Returns false, having read
// nothing outside the range, at an interior node whose children are not after it in the range.
template <class LeafBounds, class OnBox>
bool sweep(Node* nodes, const uint32_t* prims, size_t lo, size_t hi, LeafBounds& leaf_bounds,
           OnBox& on_box) {
    for (size_t i = hi; i-- > lo;) {
        const Node& node = nodes[i];
        if (!node.is_leaf() && (node.first <= i || size_t(node.first) + 1 >= hi)) return false;
        refit_node(nodes, prims, i, leaf_bounds, on_box);
    }
    return true;
}

// The nodes down to kTaskDepth ("top") and the descendant ranges of the interior ones at that
// depth ("tasks"), on the stack. valid() is false when the tree does not have its descendants in
// contiguous ranges; then only a serial sweep is safe.
struct Plan {
    std::array<uint32_t, kTopNodes> top{};
    size_t top_count = 0;
    std::array<uint32_t, kTopNodes> firsts{};  // first child of every interior top node, sorted
    size_t first_count = 0;
    std::array<uint32_t, kTopNodes / 2 + 1> task_lo{}, task_hi{};
    size_t task_count = 0;
    bool ok = true;

    explicit Plan(const Bvh& bvh) {
        const size_t n = bvh.nodes.size();
        top[top_count++] = 0;
        size_t level_begin = 0;
        for (int depth = 0; depth <= kTaskDepth && ok; ++depth) {
            const size_t level_end = top_count;
            for (size_t k = level_begin; k < level_end && ok; ++k) {
                const uint32_t i = top[k];
                const Node& node = bvh.nodes[i];
                if (node.is_leaf()) continue;
                ok = node.first > i && size_t(node.first) + 1 < n;
                if (!ok) break;
                firsts[first_count++] = node.first;
                if (depth < kTaskDepth) {
                    top[top_count++] = node.first;
                    top[top_count++] = node.first + 1;
                } else {
                    task_lo[task_count++] = node.first;
                }
            }
            level_begin = level_end;
        }
        if (!ok) return;
        // A task's range runs from its first child to the next first child of any top node.
        std::sort(firsts.begin(), firsts.begin() + first_count);
        ok = std::adjacent_find(firsts.begin(), firsts.begin() + first_count) ==
             firsts.begin() + first_count;
        size_t covered = top_count;
        for (size_t t = 0; t < task_count && ok; ++t) {
            const auto next =
                std::upper_bound(firsts.begin(), firsts.begin() + first_count, task_lo[t]);
            task_hi[t] = next == firsts.begin() + first_count ? uint32_t(n) : *next;
            ok = task_hi[t] > task_lo[t] + 1;  // holds the task root's two children
            covered += task_hi[t] - task_lo[t];
        }
        // Disjoint ranges and the top nodes together covering every node: each node is refit
        // once, and no two threads ever touch the same node.
        ok = ok && covered == n;
        std::sort(top.begin(), top.begin() + top_count);
    }
};

}  // namespace refit_detail

// leaf_bounds(std::span<const uint32_t> prims, size_t leaf) -> Aabb over the primitives of node
// `leaf`, exactly as a fresh build would compute it (so that refit bounds equal rebuild bounds bit
// for bit). on_box(i, box) sees every node's new box as it is set, from a worker thread: for trees
// derived from this one.
template <class LeafBounds, class OnBox>
void refit_with_leaf_bounds(Bvh& bvh, LeafBounds&& leaf_bounds, OnBox&& on_box) {
    using namespace refit_detail;
    Node* nodes = bvh.nodes.data();
    const uint32_t* prims = bvh.prims.data();
    const size_t n = bvh.nodes.size();
    auto serial = [&] {
        [[maybe_unused]] const bool ok = sweep(nodes, prims, 0, n, leaf_bounds, on_box);
        assert(ok && "children must come after their parent");
    };
    if (n < kParallelNodes) return serial();
    const Plan plan(bvh);
    if (!plan.ok) return serial();
    std::atomic<bool> all_ok = true;
    tbb::parallel_for(
        tbb::blocked_range<size_t>(0, plan.task_count, 1),
        [&](const tbb::blocked_range<size_t>& r) {
            for (size_t t = r.begin(); t < r.end(); ++t)
                if (!sweep(nodes, prims, plan.task_lo[t], plan.task_hi[t], leaf_bounds, on_box))
                    all_ok = false;
        });
    if (!all_ok) return serial();
    // The top nodes, deepest index first: their children are top nodes or refit task roots.
    for (size_t k = plan.top_count; k-- > 0;)
        refit_node(nodes, prims, plan.top[k], leaf_bounds, on_box);
}

template <class LeafBounds>
void refit_with_leaf_bounds(Bvh& bvh, LeafBounds&& leaf_bounds) {
    refit_with_leaf_bounds(bvh, leaf_bounds, [](size_t, const Aabb&) {});
}

}  // namespace dr
