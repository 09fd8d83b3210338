#pragma once
// Kernel-private: one ray's walks of a wide tree, closest hit and any hit, generic over an
// instruction set's traits (isa_*.h): Isa::Box, the lanes a node's slots are tested in, and
// Isa::Tri, the lanes of a leaf's packet test. The walk is traverse.h's, eight boxes at a time:
// the same slab test per box, so the same decisions.
#include <cstddef>
#include <cstdint>

#include "bvh/traverse.h"
#include "trace/kernel/slab.h"
#include "trace/mesh_trace_tree.h"
#include "trace/wide_bvh.h"

namespace dr::kernel {
namespace {

// Where the rows a ray meets first and last along each axis lie in a WideNode, in bytes: the near
// plane is lo when the direction is >= +0 (BoxRay::neg), else hi. Offsets rather than a choice
// between two row pointers, which GCC keeps on the stack and reloads for every node.
struct RowOffsets {
    uint32_t near[3], far[3];
};
inline RowOffsets row_offsets(const bool (&neg)[3]) {
    RowOffsets rows;
    for (int a = 0; a < 3; ++a) {
        const auto lo = uint32_t(offsetof(WideNode, lo) + a * sizeof(WideNode::lo[0]));
        const auto hi = uint32_t(offsetof(WideNode, hi) + a * sizeof(WideNode::hi[0]));
        rows.near[a] = neg[a] ? hi : lo;
        rows.far[a] = neg[a] ? lo : hi;
    }
    return rows;
}

// Row `offset` of n (RowOffsets), from slot g on.
inline const float* row_at(const WideNode& n, uint32_t offset, int g) {
    return reinterpret_cast<const float*>(reinterpret_cast<const char*>(&n) + offset) + g;
}

// Set in the count of a leaf slot (never a node's: its count stays 0) that the ray enters beyond
// tmin, as any hit's walk hands it to the leaf test; a leaf holds at most 255 triangles, so the bit
// is free. Every triangle of such a leaf lies in its box, which the ray's line meets only beyond
// tmin >= 0, so the leaf test may skip the packet test's part for triangles behind the origin.
inline constexpr uint32_t kEntersAhead = 0x80000000u;
inline uint32_t mark_entered_ahead(uint32_t count, int ahead_bit) {
    return count | ((uint32_t(ahead_bit & 1) & uint32_t(count != 0)) << 31);
}

// A slot on any hit's stack: a wide node (count 0) or a leaf's primitives.
struct SlotRef {
    uint32_t first, count;
};
static_assert(sizeof(SlotRef) == 8, "a compressed push stores entries as 64-bit lanes");

// One ray's slab-test constants broadcast to Box's lanes, with the node rows it reads.
template <class Box>
struct NodeRay : SlabRay<Box> {
    RowOffsets rows;
    explicit NodeRay(const BoxRay& r) : rows(row_offsets(r.neg)) {
        for (int a = 0; a < 3; ++a) {
            Box::splat(r.origin[a], this->origin[a]);
            Box::splat(r.inv_dir[a], this->inv_dir[a]);
        }
        Box::splat(r.tmin, this->tmin);
    }
};

// The slots of n that the ray enters within tmax, as a mask, Box::kLanes slots at a time. Entry
// distances go to `entry` when Entries (closest hit orders and culls by them); with `ahead`, it
// also gets the slots whose entry lies beyond tmin (the ray starts outside the box, before it).
template <class Box, bool Entries>
[[gnu::always_inline]] inline int test_node(const WideNode& n, const NodeRay<Box>& r, float tmax,
                                            float* entry, int* ahead) {
    using V = typename Box::V;
    V t1;
    Box::splat(tmax, t1);
    int hit = 0;
    if (ahead) *ahead = 0;
    for (int g = 0; g < kWidth; g += Box::kLanes) {
        V near[3], far[3], t0, exit;
        for (int a = 0; a < 3; ++a) {
            Box::load(row_at(n, r.rows.near[a], g), near[a]);
            Box::load(row_at(n, r.rows.far[a], g), far[a]);
        }
        slab_lanes<Box>(r, near, far, t1, t0, exit);
        if constexpr (Entries) Box::store(t0, entry + g);
        hit |= entered<Box>(t0, exit) << g;
        if (ahead) *ahead |= Box::gt_bits(t0, r.tmin) << g;
    }
    return hit;
}

// Slots in use (unused ones have lo > hi): the box tests a node costs, for the counters.
template <class Box>
[[gnu::always_inline]] inline int used(const WideNode& n) {
    unsigned in_use = 0;
    for (int g = 0; g < kWidth; g += Box::kLanes) {
        typename Box::V lo, hi;
        Box::load(n.lo[0] + g, lo);
        Box::load(n.hi[0] + g, hi);
        in_use |= unsigned(Box::le_bits(lo, hi)) << g;
    }
    return Box::count(in_use);
}

struct WideEntry {
    uint32_t first, count;  // a slot: count 0, wide node `first`; else prims [first, +count)
    float entry;
};

// The address of a leaf slot's packets, for the walks to ask for (prefetch_slot). An integer,
// since the walks form it for node slots too and then choose.
inline uintptr_t leaf_memory(const MeshTraceTree& tree, uint32_t first) {
    return uintptr_t(tree.packets.data()) + uintptr_t(first) * sizeof(TrianglePacket);
}

// Asks for the memory of a slot that will be visited, so that the misses of every slot to be
// visited overlap: the first four lines of a node, or of a leaf's first packet, chosen by a mask
// rather than a branch; and for a leaf of more than one packet, its second packet's lines (for
// anything else, the same first lines again, which are on their way). Any hit's counts carry
// kEntersAhead in the top bit.
[[gnu::always_inline]] inline void prefetch_slot(const MeshTraceTree& tree, uint32_t first,
                                                 uint32_t count) {
    const uintptr_t node = uintptr_t(tree.wide.nodes.data()) + uintptr_t(first) * sizeof(WideNode);
    const uintptr_t leaf_mask = uintptr_t(0) - uintptr_t(count > 0);
    const uintptr_t at = node ^ ((node ^ leaf_memory(tree, first)) & leaf_mask);
    for (uintptr_t line = 0; line < sizeof(WideNode); line += 64)
        __builtin_prefetch(reinterpret_cast<const char*>(at + line), 0, 3);
    const uintptr_t two_mask = uintptr_t(0) - uintptr_t((count & ~kEntersAhead) > kPacketLanes);
    const uintptr_t second = at + (sizeof(TrianglePacket) & two_mask);
    for (uintptr_t line = 0; line < sizeof(TrianglePacket); line += 64)
        __builtin_prefetch(reinterpret_cast<const char*>(second + line), 0, 3);
}

// Pushes the slots of `hit`, nearest on top, and asks for the memory of each. Equal entries may
// come in any order: ties between hits are settled by closer(), never by visiting order.
[[gnu::always_inline]] inline int push_nearest_last(const MeshTraceTree& tree, const WideNode& n,
                                                    int hit, const float entry[kWidth],
                                                    WideEntry* out) {
    int k = 0;
    for (int m = hit; m != 0; m &= m - 1) {
        const int s = __builtin_ctz(unsigned(m));
        const WideEntry e{n.first[s], n.count[s], entry[s]};
        prefetch_slot(tree, e.first, e.count);
        int j = k++;
        for (; j > 0 && out[j - 1].entry < e.entry; --j) out[j] = out[j - 1];
        out[j] = e;
    }
    return k;
}

// Whether the ray enters the tree's root box within tmax, and where: one box test (none for an
// empty tree). Tested before any other per-ray set-up, since most rays of a framed shot miss the
// whole mesh.
inline bool enter_root(const MeshTraceTree& tree, const BoxRay& ray, float tmax, float& entry,
                       TraceCounters& counters) {
    if (tree.empty()) return false;
    counters.box_tests += 1;
    const Node root{tree.wide.root_box.min, 0, tree.wide.root_box.max, 0};
    return slab_test(root, ray, tmax, entry);
}

// Closest hit's walk from the root (which the ray enters at `root_entry`, enter_root): the slots
// a ray enters, nearest first, a subtree skipped when it starts beyond `tmax` (equal distances are
// kept: a triangle there may tie with the best hit). `tmax` may shrink as leaves are tested:
// test_leaf(first, count) tests a leaf slot's triangles. Box tests are counted in a local added
// once per ray.
template <class Isa, class TestLeaf>
[[gnu::always_inline]] inline void walk_closest(const MeshTraceTree& tree, const BoxRay& br,
                                                float root_entry, const float& tmax,
                                                TestLeaf&& test_leaf, TraceCounters& counters) {
    using Box = typename Isa::Box;
    uint64_t boxes = 0;
    const NodeRay<Box> ray(br);
    WideEntry stack[kWideStack];
    int top = 0;
    WideEntry cur{0, 0, root_entry};
    for (bool more = true; more;) {
        if (cur.count > 0) {
            test_leaf(cur.first, cur.count);
        } else {
            // Test the node's slots; one slot entered needs no ordering.
            const WideNode& n = tree.wide.nodes[cur.first];
            float entry[kWidth];
            boxes += used<Box>(n);
            const int hit = test_node<Box, true>(n, ray, tmax, entry, nullptr);
            if (hit != 0 && (hit & (hit - 1)) == 0) {
                const int s = __builtin_ctz(unsigned(hit));
                cur = {n.first[s], n.count[s], entry[s]};
                prefetch_slot(tree, cur.first, cur.count);
                continue;
            }
            top += push_nearest_last(tree, n, hit, entry, stack + top);
        }
        // Pop the nearest slot left that does not start beyond tmax.
        more = false;
        while (top > 0 && !more) {
            cur = stack[--top];
            more = cur.entry <= widen(tmax);
        }
    }
    counters.box_tests += boxes;
}

// Whether the instruction set stores a node's slots on any hit's stack at once (Isa::push: the
// same entries, in the same order, as push_rest's loop).
template <class Isa>
concept PushesAtOnce = requires(const WideNode& n, SlotRef* out) {
    Isa::push(n, 0, 0, out);
};

// Pushes the slots of `rest`, in slot order (the highest ends on top), each with its mark, and
// asks for their memory; returns how many. Where the instruction set pushes them at once, only
// the new top is asked for, and each pop asks for the next.
template <class Isa>
[[gnu::always_inline]] inline int push_rest(const MeshTraceTree& tree, const WideNode& n, int rest,
                                            int ahead, SlotRef* out) {
    if constexpr (PushesAtOnce<Isa>) {
        const int k = Isa::push(n, rest, ahead, out);
        prefetch_slot(tree, out[k - 1].first, out[k - 1].count);
        return k;
    } else {
        int k = 0;
        for (int m = rest; m != 0; m &= m - 1) {
            const int s = __builtin_ctz(unsigned(m));
            const SlotRef e{n.first[s], mark_entered_ahead(n.count[s], ahead >> s)};
            prefetch_slot(tree, e.first, e.count);
            out[k++] = e;
        }
        return k;
    }
}

// Any hit's walk, the contract of walk_closest's except that tmax is fixed, test_leaf returns
// true to end the walk (pbrt's IntersectP), and the count it is handed carries kEntersAhead for a
// leaf the ray enters beyond tmin (mask it off before use). A fixed tmax never culls a slot the
// ray entered, so the walk keeps no entry distances; and since the first hit ends it wherever it
// is, it keeps no order either: the lowest slot hit is visited next and the others are pushed. A
// leaf slot `first_leaf` (count > 0: the occluder cache's) is tested before the root.
template <class Isa, class TestLeaf>
[[gnu::always_inline]] inline void walk_any(const MeshTraceTree& tree, const BoxRay& br, float tmax,
                                            TestLeaf&& test_leaf, TraceCounters& counters,
                                            SlotRef first_leaf) {
    using Box = typename Isa::Box;
    uint64_t boxes = 0;
    const NodeRay<Box> ray(br);
    // One more for the root under a cached leaf; a push of all at once writes kWidth entries.
    SlotRef stack[kWideStack + kWidth];
    int top = 0;
    SlotRef cur{0, 0};
    if (first_leaf.count > 0) {
        stack[top++] = cur;
        cur = first_leaf;
    }
    for (;;) {
        if (cur.count > 0) {
            if (test_leaf(cur.first, cur.count)) break;
        } else {
            // Visit the lowest slot entered next; push the others.
            const WideNode& n = tree.wide.nodes[cur.first];
            boxes += used<Box>(n);
            int ahead;
            const int hit = test_node<Box, false>(n, ray, tmax, nullptr, &ahead);
            if (hit != 0) {
                const int s = __builtin_ctz(unsigned(hit));
                cur = {n.first[s], mark_entered_ahead(n.count[s], ahead >> s)};
                prefetch_slot(tree, cur.first, cur.count);
                const int rest = hit & (hit - 1);
                if (rest != 0) top += push_rest<Isa>(tree, n, rest, ahead, stack + top);
                continue;
            }
        }
        if (top == 0) break;
        cur = stack[--top];
        if constexpr (PushesAtOnce<Isa>)
            if (top > 0) prefetch_slot(tree, stack[top - 1].first, stack[top - 1].count);
    }
    counters.box_tests += boxes;
}

}  // namespace
}  // namespace dr::kernel
