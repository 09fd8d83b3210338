#include "bvh/wide.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_for_each.h>

#include <algorithm>
#include <cassert>
#include <utility>

#include "base/huge_pages.h"

namespace dr {

namespace {

// The binary nodes that one wide node stands for: `b` opened, largest surface area first, while
// an interior node is left and opening it (one slot becomes two) still fits. Ties go to the
// lower slot, so the same binary tree always collapses the same way.
int open_slots(const Bvh& bvh, uint32_t b, uint32_t slots[kWidth]) {
    int n = 1;
    slots[0] = b;
    while (n < kWidth) {
        int widest = -1;
        float widest_area = -1.f;
        for (int k = 0; k < n; ++k) {
            const Node& node = bvh.nodes[slots[k]];
            if (node.is_leaf()) continue;
            const float a = node.box().area();
            if (a > widest_area) {
                widest = k;
                widest_area = a;
            }
        }
        if (widest < 0) break;
        const uint32_t c = bvh.nodes[slots[widest]].first;
        slots[widest] = c;
        slots[n++] = c + 1;
    }
    return n;
}

// Below this depth of the wide tree the marking hands subtrees to other threads; beyond it each
// thread walks its subtree alone (4^6 tasks at most, plenty for a few cores).
constexpr int kTaskDepth = 6;

// Sets marks[b] = 1 for every binary node that a wide node takes. Which nodes those are depends
// only on the tree, so the marks come out the same in any order of work.
void mark_wide_roots(const Bvh& bvh, std::vector<uint32_t>& marks) {
    struct Pending {
        uint32_t node;
        int depth;
    };
    auto mark_subtree = [&](uint32_t root) {
        uint32_t stack[detail::kWideStack];
        int top = 0;
        stack[top++] = root;
        while (top > 0) {
            const uint32_t b = stack[--top];
            marks[b] = 1;
            uint32_t slots[kWidth];
            const int n = open_slots(bvh, b, slots);
            for (int k = 0; k < n; ++k)
                if (!bvh.nodes[slots[k]].is_leaf()) stack[top++] = slots[k];
        }
    };
    const Pending root{0, 0};
    tbb::parallel_for_each(&root, &root + 1, [&](Pending p, tbb::feeder<Pending>& feeder) {
        if (p.depth >= kTaskDepth) return mark_subtree(p.node);
        marks[p.node] = 1;
        uint32_t slots[kWidth];
        const int n = open_slots(bvh, p.node, slots);
        for (int k = 0; k < n; ++k)
            if (!bvh.nodes[slots[k]].is_leaf()) feeder.add({slots[k], p.depth + 1});
    });
}

// The wide node of binary node `b` (a marked one); `rank` numbers the marked nodes.
WideNode wide_node_of(const Bvh& bvh, uint32_t b, const std::vector<uint32_t>& rank,
                      WideBvh& wide) {
    uint32_t slots[kWidth];
    const int n = open_slots(bvh, b, slots);
    WideNode node{};
    const uint32_t w = rank[b];
    for (int k = 0; k < kWidth; ++k) {
        if (k >= n) {
            set_slot_box(node, k, Aabb{});
            continue;
        }
        const Node& child = bvh.nodes[slots[k]];
        set_slot_box(node, k, child.box());
        node.first[k] = child.is_leaf() ? child.first : rank[slots[k]];
        node.count[k] = child.count;
        wide.slot_of[slots[k]] = w * kWidth + uint32_t(k);
    }
    return node;
}

}  // namespace

WideBvh collapse(const Bvh& bvh) {
    WideBvh wide;
    collapse_into(bvh, wide);
    return wide;
}

void collapse_into(const Bvh& bvh, WideBvh& wide) {
    if (bvh.empty()) {
        wide.nodes.clear();
        wide.slot_of.clear();
        return;
    }
    const size_t n = bvh.nodes.size();
    wide.root_box = bvh.nodes[0].box();
    // Mark, number the marks in binary order (an exclusive scan: rank[n] is the count), fill.
    std::vector<uint32_t>& rank = wide.rank_scratch;
    resize_on_huge_pages(rank, n + 1);
    std::fill(rank.begin(), rank.end(), 0);
    resize_on_huge_pages(wide.slot_of, n);
    std::fill(wide.slot_of.begin(), wide.slot_of.end(), kNoSource);
    mark_wide_roots(bvh, rank);
    uint32_t count = 0;
    for (size_t b = 0; b <= n; ++b) count += std::exchange(rank[b], count);
    resize_on_huge_pages(wide.nodes, count);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 4096),
                      [&](const tbb::blocked_range<size_t>& r) {
                          for (size_t b = r.begin(); b < r.end(); ++b)
                              if (rank[b + 1] != rank[b])
                                  wide.nodes[rank[b]] = wide_node_of(bvh, uint32_t(b), rank, wide);
                      });
}

}  // namespace dr
