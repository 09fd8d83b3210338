#pragma once
// An 8-wide tree for SIMD traversal, derived from the binary tree, which stays the contract
// (docs/design.md): it is what is built, refit exactly and validated. `collapse` derives the wide
// tree once per build; every binary node that became a wide slot knows that slot, so a refit
// writes each box it recomputes straight into the wide tree too (refit_mesh_tree), bit for bit the
// binary box.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "bvh/bvh.h"
#include "bvh/traverse.h"

namespace dr {

inline constexpr int kWidth = 8;
inline constexpr uint32_t kNoSource = 0xffffffffu;
// A stack that any walk of a wide tree fits in: its depth is at most the binary tree's, and each
// level pushes at most kWidth - 1 slots.
inline constexpr int kWideStack = kTraversalStack * (kWidth - 1);

// The child boxes as rows, so that one vector register holds one bound of four or eight slots.
// An unused slot has the empty box (+inf .. -inf), which no ray enters (its entry is +inf, its
// exit -inf).
struct alignas(64) WideNode {
    float lo[3][kWidth];
    float hi[3][kWidth];
    // Interior slot: its wide node. Leaf slot: where its primitives start, as the tree's owner
    // lays them out (collapse leaves the binary leaf's `first`, an index into its prims).
    uint32_t first[kWidth];
    uint32_t count[kWidth];  // leaf slot: its number of primitives (> 0); otherwise 0
};
static_assert(sizeof(WideNode) == 32 * kWidth, "a cache line per two slots");

struct WideBvh {
    std::vector<WideNode> nodes;  // nodes[0] holds the root's children (or the root leaf)
    // Per binary node: the wide slot (node * kWidth + slot) that holds its box, or kNoSource for
    // the binary nodes opened inside a wide node.
    std::vector<uint32_t> slot_of;
    Aabb root_box;

    bool empty() const { return nodes.empty(); }
};

// The wide tree of a binary one: each wide node takes a binary node and opens its descendants
// into at most kWidth slots, chosen so that the wide nodes' summed surface area (the wide nodes a
// ray is expected to visit) is the least any such tree has (wide_bvh.cpp). Wide nodes are
// numbered in the order of the binary nodes they take, so children follow their parent and the
// result does not depend on the number of threads.
WideBvh collapse(const Bvh& bvh);
// The same into `wide`, keeping its storage: an animation rebuilds often, and fresh memory for
// every rebuild costs page faults comparable to the collapse itself.
void collapse_into(const Bvh& bvh, WideBvh& wide);

inline void set_slot_box(WideNode& w, int k, const Aabb& box) {
    for (int a = 0; a < 3; ++a) {
        w.lo[a][k] = box.min[a];
        w.hi[a][k] = box.max[a];
    }
}

// The box of binary node `b` after it changed (for refits that write both trees at once).
inline void update_slot(WideBvh& wide, size_t b, const Aabb& box) {
    const uint32_t s = wide.slot_of[b];
    if (s != kNoSource) set_slot_box(wide.nodes[s / kWidth], int(s % kWidth), box);
}

}  // namespace dr
