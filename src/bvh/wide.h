#pragma once
// An 8-wide tree for SIMD traversal, derived from the binary tree, which stays the contract
// (DESIGN.md): it is what is built, refit exactly and validated. `collapse` derives the wide tree
// once per build; every binary node that became a wide slot knows that slot, so a refit writes
// each box it recomputes straight into the wide tree too (refit_mesh_tree in mesh_bvh.h), bit for
// bit the binary box. The traversal is that of traverse.h eight boxes at a time, with the same
// slab test in AVX2 or SSE2 lanes (AVX-512 walks use AVX2's), chosen at run time (simd_isa.h):
// the same IEEE operations in the same order, so the same decisions per box.
#include <immintrin.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "bvh/bvh.h"
#include "bvh/simd_isa.h"
#include "bvh/traverse.h"
#include "geom/triangle_packet.h"

namespace dr {

inline constexpr int kWidth = 8;
inline constexpr uint32_t kNoSource = 0xffffffffu;

// The child boxes as rows, so that one SSE register holds one bound of four slots. Eight slots
// rather than four: on W1 (single thread) tracing is about 5% faster, with fewer levels and each
// node's four cache lines asked for at once. An unused slot has the empty box (+inf .. -inf),
// which no ray enters (its entry is +inf, its exit -inf).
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
    // The collapse's own scratch (per binary node, plus one), kept to spare rebuilds page faults.
    std::vector<uint32_t> rank_scratch;
    std::vector<float> cost_scratch;

    bool empty() const { return nodes.empty(); }
};

// The wide tree of a binary one: each wide node takes a binary node and opens its descendants
// into at most kWidth slots, chosen so that the wide nodes' summed surface area (the wide nodes a
// ray is expected to visit) is the least any such tree has (wide.cpp). Wide nodes are numbered in
// the order of the binary nodes they take, so children follow their parent and the result does
// not depend on the number of threads.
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

namespace detail {

// Where the rows a ray meets first and last along each axis lie in a WideNode, in bytes
// (row_offsets): the near plane is lo when the direction is >= +0 (BoxRay::neg), else hi. Offsets
// rather than a choice between two row pointers, which GCC keeps on the stack and reloads for every
// node.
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
inline RowOffsets row_offsets(const BoxRay& r) {
    return row_offsets(r.neg);
}

// Row `offset` of n (RowOffsets), from slot g on.
inline const float* row_at(const WideNode& n, uint32_t offset, int g) {
    return reinterpret_cast<const float*>(reinterpret_cast<const char*>(&n) + offset) + g;
}

// Set in the count of a leaf slot (never a node's: its count stays 0) that the ray enters beyond
// tmin, as any hit's walk hands it to the leaf test; a leaf holds at most 255 triangles, so the bit
// is free. Every triangle of such a leaf lies in its box, which the ray's line meets only beyond
// tmin >= 0, so the leaf test may skip the packet test's part for triangles behind the origin
// (any_hit in mesh_bvh.h).
inline constexpr uint32_t kEntersAhead = 0x80000000u;
inline uint32_t mark_entered_ahead(uint32_t count, int ahead_bit) {
    return count | ((uint32_t(ahead_bit & 1) & uint32_t(count != 0)) << 31);
}

// A slot on any hit's stack: a wide node (count 0) or a leaf's primitives.
struct SlotRef {
    uint32_t first, count;
};
static_assert(sizeof(SlotRef) == 8, "Avx512Slots::push stores entries as 64-bit lanes");

// Per-ray constants of the slab test in lanes: traverse.h's BoxRay, broadcast to four slots
// (SSE2) or all eight (AVX2).
struct SseRay {
    __m128 origin[3], inv_dir[3];
    RowOffsets rows;
    __m128 tmin;
};
struct AvxRay {
    __m256 origin[3], inv_dir[3];
    RowOffsets rows;
    __m256 tmin;
};

// The slab test of traverse.h on the slots [g, g + 4) in SSE lanes: _mm_max_ps(a, b) is
// `a > b ? a : b` and _mm_min_ps(a, b) is `a < b ? a : b`, exactly the scalar selections, so NaN
// lanes are ignored the same way. Entry distances go to `entry` when Entries (closest hit orders
// and culls by them; any hit needs none); returns the mask of lanes hit. With `ahead`, it also gets
// the lanes whose entry lies beyond tmin (the ray starts outside the box, before it).
struct Sse2Slots {
    using Lanes = SseLanes;  // how the leaves' triangle packets are tested
    static SseRay ray(const BoxRay& r) {
        SseRay w;
        w.rows = row_offsets(r);
        for (int a = 0; a < 3; ++a) {
            w.origin[a] = _mm_set1_ps(r.origin[a]);
            w.inv_dir[a] = _mm_set1_ps(r.inv_dir[a]);
        }
        w.tmin = _mm_set1_ps(r.tmin);
        return w;
    }
    template <bool Entries>
    static int test(const WideNode& n, const SseRay& r, float tmax, float entry[kWidth],
                    int* ahead = nullptr) {
        int hit = 0;
        if (ahead) *ahead = 0;
        for (int g = 0; g < kWidth; g += 4) {
            __m128 t0 = r.tmin, t1 = _mm_set1_ps(tmax);
            for (int a = 0; a < 3; ++a) {
                const __m128 lo = _mm_load_ps(row_at(n, r.rows.near[a], g));
                const __m128 hi = _mm_load_ps(row_at(n, r.rows.far[a], g));
                const __m128 tn = _mm_mul_ps(_mm_sub_ps(lo, r.origin[a]), r.inv_dir[a]);
                const __m128 tf = _mm_mul_ps(_mm_sub_ps(hi, r.origin[a]), r.inv_dir[a]);
                t0 = _mm_max_ps(tn, t0);
                t1 = _mm_min_ps(tf, t1);
            }
            if constexpr (Entries) _mm_storeu_ps(entry + g, t0);
            const __m128 exit = _mm_mul_ps(t1, _mm_set1_ps(1.f + 2.f * kGamma3));  // widen()
            hit |= _mm_movemask_ps(_mm_cmple_ps(t0, exit)) << g;
            if (ahead) *ahead |= _mm_movemask_ps(_mm_cmpgt_ps(t0, r.tmin)) << g;
        }
        return hit;
    }
    // Slots in use (unused ones have lo > hi): the box tests a node costs, for the counters. The
    // bit count is spelled out: the baseline ISA has no popcnt, and the library call it would
    // otherwise be costs a call per node.
    static int used(const WideNode& n) {
        unsigned used = 0;
        for (int g = 0; g < kWidth; g += 4)
            used |= unsigned(_mm_movemask_ps(
                        _mm_cmple_ps(_mm_load_ps(n.lo[0] + g), _mm_load_ps(n.hi[0] + g))))
                    << g;
        used = used - ((used >> 1) & 0x55u);
        used = (used & 0x33u) + ((used >> 2) & 0x33u);
        return int((used + (used >> 4)) & 0x0fu);
    }
};

// The same on all eight slots in AVX lanes (the same operations: _mm256_max_ps and _mm256_min_ps
// select as their SSE forms do, and no FMA is enabled, so no product is fused into a sum).
struct Avx2Slots {
    using Lanes = AvxLanes;
    DR_TARGET_AVX2 static AvxRay ray(const BoxRay& r) {
        AvxRay w;
        w.rows = row_offsets(r);
        for (int a = 0; a < 3; ++a) {
            w.origin[a] = _mm256_set1_ps(r.origin[a]);
            w.inv_dir[a] = _mm256_set1_ps(r.inv_dir[a]);
        }
        w.tmin = _mm256_set1_ps(r.tmin);
        return w;
    }
    template <bool Entries>
    DR_TARGET_AVX2 static int test(const WideNode& n, const AvxRay& r, float tmax,
                                   float entry[kWidth], int* ahead = nullptr) {
        __m256 t0 = r.tmin, t1 = _mm256_set1_ps(tmax);
        for (int a = 0; a < 3; ++a) {
            const __m256 lo = _mm256_load_ps(row_at(n, r.rows.near[a], 0));
            const __m256 hi = _mm256_load_ps(row_at(n, r.rows.far[a], 0));
            const __m256 tn = _mm256_mul_ps(_mm256_sub_ps(lo, r.origin[a]), r.inv_dir[a]);
            const __m256 tf = _mm256_mul_ps(_mm256_sub_ps(hi, r.origin[a]), r.inv_dir[a]);
            t0 = _mm256_max_ps(tn, t0);
            t1 = _mm256_min_ps(tf, t1);
        }
        if constexpr (Entries) _mm256_storeu_ps(entry, t0);
        const __m256 exit = _mm256_mul_ps(t1, _mm256_set1_ps(1.f + 2.f * kGamma3));  // widen()
        if (ahead) *ahead = _mm256_movemask_ps(_mm256_cmp_ps(t0, r.tmin, _CMP_GT_OQ));
        return _mm256_movemask_ps(_mm256_cmp_ps(t0, exit, _CMP_LE_OQ));
    }
    // Sse2Slots::used in three instructions.
    DR_TARGET_AVX2 static int used(const WideNode& n) {
        const __m256 in_use =
            _mm256_cmp_ps(_mm256_load_ps(n.lo[0]), _mm256_load_ps(n.hi[0]), _CMP_LE_OQ);
        return _mm_popcnt_u32(unsigned(_mm256_movemask_ps(in_use)));
    }
};

// Avx2Slots' node test in a walk compiled for AVX-512, whose leaves test two packets at once
// (Avx512Lanes): a leaf of 9-16 triangles, the most common in explode's refit tree, is then one
// test and no loop. One thread, three alternating pairs of runs: explode's shadow rays on the
// refit tree 0.72-0.73 -> 0.76-0.77 Mrays/s (0.89-0.90 -> 0.94-0.97 of Embree), W1 and twist
// within noise.
struct Avx512Slots : Avx2Slots {
    using Lanes = Avx512Lanes;
    // Stores the slots of `rest` as any hit's stack entries (SlotRef: first, then the count
    // marked kEntersAhead where `ahead`), lowest slot first, as the scalar loop pushes them;
    // returns how many. It writes eight entries at `out`, those past the count being zero.
    DR_TARGET_AVX512 static int push(const WideNode& n, int rest, int ahead, SlotRef* out) {
        const __m256i first = _mm256_load_si256(reinterpret_cast<const __m256i*>(n.first));
        const __m256i count = _mm256_load_si256(reinterpret_cast<const __m256i*>(n.count));
        const __mmask8 leaf = _mm256_test_epi32_mask(count, count);
        const __m256i flagged = _mm256_mask_or_epi32(count, leaf & __mmask8(ahead), count,
                                                     _mm256_set1_epi32(int(kEntersAhead)));
        // Interleaved: first[0], flagged[0], first[1], ... (index 16 + k is flagged[k]).
        const __m512i pairs =
            _mm512_set_epi32(23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
        const __m512i refs = _mm512_permutex2var_epi32(_mm512_castsi256_si512(first), pairs,
                                                       _mm512_castsi256_si512(flagged));
        _mm512_storeu_si512(out, _mm512_maskz_compress_epi64(__mmask8(rest), refs));
        return _mm_popcnt_u32(unsigned(rest));
    }
};

struct WideEntry {
    uint32_t first, count;  // a slot: count 0, wide node `first`; else prims [first, +count)
    float entry;
};

// Depth of the wide tree is at most the binary tree's; each level pushes at most kWidth - 1.
inline constexpr int kWideStack = kTraversalStack * (kWidth - 1);

// Always inlined, as every helper that only prefetches must be: GCC finds such a function free of
// side effects and drops the calls it does not inline. Until this was spelled out, no walk asked
// for a leaf's packets and the closest-hit walk asked for no node at all (objdump: no
// prefetcht0); W1 with two threads, two runs each side by side: primary rays on the refit tree
// 1.04 / 0.92 -> 1.21 / 1.14 of Embree, shadow rays 0.83 / 0.86 -> 0.90 / 0.92.
template <class T>
[[gnu::always_inline]] inline void prefetch_lines(const T* p) {
    for (size_t line = 0; line < sizeof(T); line += 64)
        _mm_prefetch(reinterpret_cast<const char*>(p) + line, _MM_HINT_T0);
}

// Asks for the memory of a slot that will be visited: traversal waits on memory more than on
// arithmetic, so the misses of every slot to be visited should overlap. That includes the slot
// visited next, at once: its lines are then all on their way before the first is used (one
// thread, benchmark, two runs each side by side: shadow rays on explode's rebuilt tree 0.84 ->
// 0.91 of Embree, W1 and twist 1-4% faster). The first four lines from the slot's memory
// (leaf_memory(first) for a leaf, see walk_closest), chosen without a branch: a node is four
// lines, and a leaf's first four hold its first packet but for the ids and the last row's tail.
// Choosing by a branch, with a loop over the leaf's packets, cost more in mispredictions than it
// gained (the same benchmark, two pairs of runs: explode's shadow rays 0.78 / 0.78 -> 0.81 / 0.79
// of Embree on the refit tree, 0.91 / 0.91 -> 0.93 / 0.92 on the rebuilt one; W1 and twist within
// noise). The choice is a mask, since GCC had compiled `count > 0 ? leaf : node` into a branch
// again (objdump); two alternating pairs of runs, one thread: W1's shadow rays 1.05 / 1.03 ->
// 1.09 / 1.08 of Embree on the rebuilt tree, explode's within noise (0.87 / 0.88 -> 0.89 / 0.88
// on the refit tree). Asking for 320 or 640 bytes of a leaf (its whole first packet, or both) was
// no better: explode's refit tree 0.84 / 0.88 and 0.83 / 0.86 against 0.86 / 0.87. Since leaves
// are tested two packets at a time (AVX-512, triangle_packet.h), a leaf of more than one packet
// also gets its second packet's five lines asked for, from an address chosen by a mask (for a
// node or a one-packet leaf, the same first lines again, which are on their way). One thread,
// three alternating pairs (AVX-512): explode's shadow rays on the refit tree 0.98 / 0.98 / 0.98
// -> 1.01 / 1.01 / 0.97 of Embree, on the rebuilt tree 1.07 / 1.04 / 1.05 -> 1.08 / 1.07 / 1.07;
// W1 3-6% faster on both kinds of ray (two pairs), twist within noise.
template <class LeafMemory>
[[gnu::always_inline]] inline void prefetch_slot(const WideBvh& tree, uint32_t first,
                                                 uint32_t count, LeafMemory& leaf_memory) {
    const uintptr_t node = uintptr_t(tree.nodes.data()) + uintptr_t(first) * sizeof(WideNode);
    const uintptr_t leaf_mask = uintptr_t(0) - uintptr_t(count > 0);
    const uintptr_t at = node ^ ((node ^ leaf_memory(first)) & leaf_mask);
    for (uintptr_t line = 0; line < sizeof(WideNode); line += 64)
        _mm_prefetch(reinterpret_cast<const char*>(at + line), _MM_HINT_T0);
    // Any hit's counts carry a flag in the top bit.
    const uintptr_t two_mask = uintptr_t(0) - uintptr_t((count & ~kEntersAhead) > kPacketLanes);
    const uintptr_t second = at + (sizeof(TrianglePacket) & two_mask);
    for (uintptr_t line = 0; line < sizeof(TrianglePacket); line += 64)
        _mm_prefetch(reinterpret_cast<const char*>(second + line), _MM_HINT_T0);
}

// Pushes the slots of `hit`, nearest on top, and asks for the memory of each. Equal entries may
// come in any order: ties between hits are settled by the caller's closer(), never by visiting
// order.
template <class LeafMemory>
[[gnu::always_inline]] inline int push_nearest_last(const WideBvh& tree, const WideNode& n, int hit,
                                                    const float entry[kWidth], WideEntry* out,
                                                    LeafMemory& leaf_memory) {
    int k = 0;
    for (int m = hit; m != 0; m &= m - 1) {
        const int s = __builtin_ctz(unsigned(m));
        const WideEntry e{n.first[s], n.count[s], entry[s]};
        prefetch_slot(tree, e.first, e.count, leaf_memory);
        int j = k++;
        for (; j > 0 && out[j - 1].entry < e.entry; --j) out[j] = out[j - 1];
        out[j] = e;
    }
    return k;
}

// Whether the ray enters the tree's root box within tmax, and where: one box test (none for an
// empty tree). The queries test this before any other per-ray setup, because most rays of a
// framed shot miss the whole mesh (59% of W1's primary rays): W1 frame 19 on one thread, side by
// side, primary rays took 16.7 ms setting up the triangle test first and 16.0 ms this way.
inline bool enter_root(const WideBvh& tree, const BoxRay& ray, float tmax, float& entry,
                       TraceCounters& counters) {
    if (tree.empty()) return false;
    counters.box_tests += 1;
    const Node root{tree.root_box.min, 0, tree.root_box.max, 0};
    return slab_test(root, ray, tmax, entry);
}

// Closest hit's walk from the root (which the ray enters at `root_entry`, enter_root): the
// slots a ray enters, nearest first, a subtree skipped when it starts beyond `tmax` (equal
// distances are kept: a triangle there may tie with the best hit). `tmax` may shrink as leaves
// are tested. leaf(Slots::Lanes{}) makes the ray's leaf test once per walk (its constants in
// those lanes), which is then called as test(first, count) on each leaf slot's primitives (their
// triangle packets, if any), and leaf_memory(first) is the address of a leaf slot's memory, which
// is asked for ahead of that (prefetch_slot). Box tests are counted here, in a local added once per
// ray. Slots is Sse2Slots or Avx2Slots; the walk is always inlined into an entry point compiled for
// that ISA (walk below).
template <class Slots, class Leaf, class LeafMemory>
[[gnu::always_inline]] inline void walk_closest(const WideBvh& tree, const BoxRay& br,
                                                float root_entry, const float& tmax, Leaf& leaf,
                                                LeafMemory& leaf_memory, TraceCounters& counters) {
    uint64_t boxes = 0;
    const auto wr = Slots::ray(br);
    auto test_leaf = leaf(typename Slots::Lanes{});
    WideEntry stack[kWideStack];
    int top = 0;
    WideEntry cur{0, 0, root_entry};
    for (bool more = true; more;) {
        if (cur.count > 0) {
            test_leaf(cur.first, cur.count);
        } else {
            const WideNode& n = tree.nodes[cur.first];
            float entry[kWidth];
            boxes += Slots::used(n);
            const int hit = Slots::template test<true>(n, wr, tmax, entry);
            if (hit != 0 && (hit & (hit - 1)) == 0) {  // one slot: nothing to order
                const int s = __builtin_ctz(unsigned(hit));
                cur = {n.first[s], n.count[s], entry[s]};
                prefetch_slot(tree, cur.first, cur.count, leaf_memory);
                continue;
            }
            top += push_nearest_last(tree, n, hit, entry, stack + top, leaf_memory);
        }
        // The nearest slot left that does not start beyond tmax.
        more = false;
        while (top > 0 && !more) {
            cur = stack[--top];
            more = cur.entry <= widen(tmax);
        }
    }
    counters.box_tests += boxes;
}

// Any hit's walk, the same contract as walk_closest's except that tmax is fixed, the leaf test
// returns true to end the walk (pbrt's IntersectP), and the count it is handed carries
// kEntersAhead for a leaf the ray enters beyond tmin (mask it off before use). A fixed
// tmax never culls a slot the ray entered, so the walk keeps no entry distances; and since the
// first hit ends it wherever it is, it keeps no order either: the lowest slot hit is visited
// next and the others are pushed. Nearest first cost more than it saved: on W1 frame 19 (one
// thread) shadow rays traced 2.64 Mrays/s near first and 2.92 in slot order (twist: 3.50 and
// 3.98); and this walk against walk_closest's loop in slot order: 11.45 -> 10.85 ms.
// A leaf slot `first_leaf` (count > 0: the occluder cache's, mesh_bvh.h) is tested before the
// root, in the walk's own lanes rather than SSE2's apart from the walk (one thread, two
// alternating pairs: explode's shadow rays on the rebuilt tree 1.04 / 1.01 -> 1.07 / 1.04 of
// Embree, the refit tree, W1 and twist within noise).
// With AVX-512 (Slots::push), a node's other slots go to the stack in one compressed
// store, with no loop, and only the slot that is now on top is asked for; each pop then asks for
// the next. The loop's branch and its per-slot work had cost more than asking for every slot
// early saved: one thread, alternating pairs of runs, explode's shadow rays on the refit tree
// 0.89-0.99 -> 1.05-1.07 of Embree (six pairs over two forms of the change; one more pair, in a
// slow phase of the host, read 0.96 for both), the rebuilt tree 1.04-1.11 -> 1.09-1.15; W1
// and twist within noise. The same prefetching with AVX2's scalar pushes was no faster (0.94 / 0.94
// -> 0.92 / 0.92), so AVX2 and SSE2 keep their loop. Either way the same slots are pushed in the
// same order, so every ISA makes the same decisions.
template <class Slots, class Leaf, class LeafMemory>
[[gnu::always_inline]] inline void walk_any(const WideBvh& tree, const BoxRay& br, float,
                                            const float& tmax_ref, Leaf& leaf,
                                            LeafMemory& leaf_memory, TraceCounters& counters,
                                            SlotRef first_leaf) {
    uint64_t boxes = 0;
    const float tmax = tmax_ref;
    const auto wr = Slots::ray(br);
    auto test_leaf = leaf(typename Slots::Lanes{});
    constexpr bool kCompress = requires {
        &Slots::push;
    };  // Avx512Slots' compressed push
    // One more for the root under a cached leaf; a compressed push writes kWidth entries from the
    // top, one of them at least pushed.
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
            const WideNode& n = tree.nodes[cur.first];
            boxes += Slots::used(n);
            int ahead;
            int hit = Slots::template test<false>(n, wr, tmax, nullptr, &ahead);
            if (hit != 0) {
                const int s = __builtin_ctz(unsigned(hit));
                cur = {n.first[s], mark_entered_ahead(n.count[s], ahead >> s)};
                prefetch_slot(tree, cur.first, cur.count, leaf_memory);
                const int rest = hit & (hit - 1);
                if constexpr (kCompress) {
                    if (rest == 0) continue;
                    top += Slots::push(n, rest, ahead, stack + top);
                    prefetch_slot(tree, stack[top - 1].first, stack[top - 1].count, leaf_memory);
                } else {
                    for (hit = rest; hit != 0; hit &= hit - 1) {
                        const int k = __builtin_ctz(unsigned(hit));
                        const SlotRef e{n.first[k], mark_entered_ahead(n.count[k], ahead >> k)};
                        prefetch_slot(tree, e.first, e.count, leaf_memory);
                        stack[top++] = e;
                    }
                }
                continue;
            }
        }
        if (top == 0) break;
        cur = stack[--top];
        if constexpr (kCompress)
            if (top > 0)
                prefetch_slot(tree, stack[top - 1].first, stack[top - 1].count, leaf_memory);
    }
    counters.box_tests += boxes;
}

// Which walk: closest hit's or any hit's.
enum class Query { closest, any };

// `first_leaf`: any hit's (walk_any); closest hit takes none.
template <Query Q, class Slots, class Leaf, class LeafMemory>
[[gnu::always_inline]] inline void walk_query(const WideBvh& tree, const BoxRay& ray,
                                              float root_entry, const float& tmax, Leaf& leaf,
                                              LeafMemory& leaf_memory, TraceCounters& counters,
                                              SlotRef first_leaf) {
    if constexpr (Q == Query::closest)
        walk_closest<Slots>(tree, ray, root_entry, tmax, leaf, leaf_memory, counters);
    else
        walk_any<Slots>(tree, ray, root_entry, tmax, leaf, leaf_memory, counters, first_leaf);
}

template <Query Q, class Leaf, class LeafMemory>
void walk_sse2(const WideBvh& tree, const BoxRay& ray, float root_entry, const float& tmax,
               Leaf& leaf, LeafMemory& leaf_memory, TraceCounters& counters, SlotRef first_leaf) {
    walk_query<Q, Sse2Slots>(tree, ray, root_entry, tmax, leaf, leaf_memory, counters, first_leaf);
}

// The same walk compiled for AVX2, leaf tests included (they inline into it).
template <Query Q, class Leaf, class LeafMemory>
DR_TARGET_AVX2 void walk_avx2(const WideBvh& tree, const BoxRay& ray, float root_entry,
                              const float& tmax, Leaf& leaf, LeafMemory& leaf_memory,
                              TraceCounters& counters, SlotRef first_leaf) {
    walk_query<Q, Avx2Slots>(tree, ray, root_entry, tmax, leaf, leaf_memory, counters, first_leaf);
}

template <Query Q, class Leaf, class LeafMemory>
DR_TARGET_AVX512 void walk_avx512(const WideBvh& tree, const BoxRay& ray, float root_entry,
                                  const float& tmax, Leaf& leaf, LeafMemory& leaf_memory,
                                  TraceCounters& counters, SlotRef first_leaf) {
    walk_query<Q, Avx512Slots>(tree, ray, root_entry, tmax, leaf, leaf_memory, counters,
                               first_leaf);
}

// Walks with the instruction set chosen for tracing (simd_isa.h). All give the same answer for
// every ray, box and triangle tests included.
template <Query Q, class Leaf, class LeafMemory>
void walk(const WideBvh& tree, const BoxRay& ray, float root_entry, const float& tmax, Leaf&& leaf,
          LeafMemory&& leaf_memory, TraceCounters& counters, SlotRef first_leaf = {0, 0}) {
    const SimdIsa isa = trace_isa();
    if (isa == SimdIsa::avx512)
        walk_avx512<Q>(tree, ray, root_entry, tmax, leaf, leaf_memory, counters, first_leaf);
    else if (isa == SimdIsa::avx2)
        walk_avx2<Q>(tree, ray, root_entry, tmax, leaf, leaf_memory, counters, first_leaf);
    else
        walk_sse2<Q>(tree, ray, root_entry, tmax, leaf, leaf_memory, counters, first_leaf);
}

}  // namespace detail

}  // namespace dr
