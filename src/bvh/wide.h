#pragma once
// An 8-wide tree for SIMD traversal, derived from the binary tree, which stays the contract
// (DESIGN.md): it is what is built, refit exactly and validated. `collapse` derives the wide tree
// once per build; every binary node that became a wide slot knows that slot, so a refit writes
// each box it recomputes straight into the wide tree too (refit_mesh_tree in mesh_bvh.h), bit for
// bit the binary box. The traversal is that of traverse.h eight boxes at a time, with the same
// slab test in SSE lanes (the same IEEE operations in the same order, so the same decisions per
// box).
#include <xmmintrin.h>

#include <algorithm>
#include <cstdint>
#include <vector>

#include "bvh/bvh.h"
#include "bvh/traverse.h"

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

    bool empty() const { return nodes.empty(); }
};

// The wide tree of a binary one: each wide node takes a binary node and opens its interior
// descendants, largest surface area first, until it has kWidth slots or only leaves. Wide nodes
// are numbered in the order of the binary nodes they take, so children follow their parent and
// the result does not depend on the number of threads.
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

// Per-ray constants of the slab test in lanes: traverse.h's BoxRay, broadcast.
struct WideRay {
    __m128 origin[3], inv_dir[3];
    int near_row[3];  // 0: the near plane is lo (direction >= +0), 1: hi
    __m128 tmin;
    explicit WideRay(const BoxRay& r) : tmin(_mm_set1_ps(r.tmin)) {
        for (int a = 0; a < 3; ++a) {
            origin[a] = _mm_set1_ps(r.origin[a]);
            inv_dir[a] = _mm_set1_ps(r.inv_dir[a]);
            near_row[a] = r.neg[a] ? 1 : 0;
        }
    }
};

// slab_test of traverse.h on all slots, four at a time: _mm_max_ps(a, b) is `a > b ? a : b` and
// _mm_min_ps(a, b) is `a < b ? a : b`, exactly the scalar selections, so NaN lanes are ignored the
// same way. Returns the mask of lanes hit; entry distances go to `entry`.
inline int slab_test_slots(const WideNode& n, const WideRay& r, float tmax, float entry[kWidth]) {
    int hit = 0;
    for (int g = 0; g < kWidth; g += 4) {
        __m128 t0 = r.tmin, t1 = _mm_set1_ps(tmax);
        for (int a = 0; a < 3; ++a) {
            const float* rows[2] = {n.lo[a] + g, n.hi[a] + g};
            const __m128 lo = _mm_load_ps(rows[r.near_row[a]]);
            const __m128 hi = _mm_load_ps(rows[1 - r.near_row[a]]);
            const __m128 tn = _mm_mul_ps(_mm_sub_ps(lo, r.origin[a]), r.inv_dir[a]);
            const __m128 tf = _mm_mul_ps(_mm_sub_ps(hi, r.origin[a]), r.inv_dir[a]);
            t0 = _mm_max_ps(tn, t0);
            t1 = _mm_min_ps(tf, t1);
        }
        _mm_storeu_ps(entry + g, t0);
        const __m128 exit = _mm_mul_ps(t1, _mm_set1_ps(1.f + 2.f * kGamma3));  // widen()
        hit |= _mm_movemask_ps(_mm_cmple_ps(t0, exit)) << g;
    }
    return hit;
}

// Slots in use (unused ones have lo > hi): the box tests a node costs, for the counters.
inline int used_slots(const WideNode& n) {
    int used = 0;
    for (int g = 0; g < kWidth; g += 4)
        used |= _mm_movemask_ps(_mm_cmple_ps(_mm_load_ps(n.lo[0] + g), _mm_load_ps(n.hi[0] + g)))
                << g;
    return __builtin_popcount(unsigned(used));
}

struct WideEntry {
    uint32_t first, count;  // a slot: count 0, wide node `first`; else prims [first, +count)
    float entry;
};

// The slots of `hit` ordered far to near, so that pushing them in this order pops the nearest
// first. Equal entries may come in any order: ties between hits are settled by the caller's
// closer(), never by visiting order.
inline int far_to_near(const WideNode& n, int hit, const float entry[kWidth],
                       WideEntry out[kWidth]) {
    int k = 0;
    for (int s = 0; s < kWidth; ++s) {
        if (!(hit & (1 << s))) continue;
        WideEntry e{n.first[s], n.count[s], entry[s]};
        int j = k++;
        for (; j > 0 && out[j - 1].entry < e.entry; --j) out[j] = out[j - 1];
        out[j] = e;
    }
    return k;
}

// Depth of the wide tree is at most the binary tree's; each level pushes at most kWidth - 1.
inline constexpr int kWideStack = kTraversalStack * (kWidth - 1);

// The walk of both queries: slots nearest first, a subtree skipped when it starts beyond `tmax`
// (equal distances are kept: a triangle there may tie with the best hit). `tmax` may shrink as
// leaves are tested; leaf(first, count) tests a leaf slot's primitives and returns true to end
// the walk, and prefetch_leaf(first, count) may ask for their memory ahead of that. Box tests are
// counted here, in a local added once per ray.
template <class T>
void prefetch_lines(const T* p) {
    for (size_t line = 0; line < sizeof(T); line += 64)
        _mm_prefetch(reinterpret_cast<const char*>(p) + line, _MM_HINT_T0);
}

template <class Leaf, class PrefetchLeaf>
void walk(const WideBvh& tree, const Ray& ray, const float& tmax, Leaf&& leaf,
          PrefetchLeaf&& prefetch_leaf, TraceCounters& counters) {
    if (tree.empty()) return;
    const BoxRay br(ray);
    float root_entry;
    uint64_t boxes = 1;
    const Node root{tree.root_box.min, 0, tree.root_box.max, 0};
    if (slab_test(root, br, tmax, root_entry)) {
        const WideRay wr(br);
        WideEntry stack[kWideStack];
        int top = 0;
        WideEntry cur{0, 0, root_entry};
        for (bool more = true; more;) {
            if (cur.count > 0) {
                if (leaf(cur.first, cur.count)) break;
            } else {
                const WideNode& n = tree.nodes[cur.first];
                float entry[kWidth];
                boxes += used_slots(n);
                const int hit = slab_test_slots(n, wr, tmax, entry);
                // Traversal waits on memory more than on arithmetic: ask for every slot that
                // will be visited now, so that their misses overlap.
                for (int m = hit; m != 0; m &= m - 1) {
                    const int s = __builtin_ctz(unsigned(m));
                    if (n.count[s] > 0)
                        prefetch_leaf(n.first[s], n.count[s]);
                    else
                        prefetch_lines(&tree.nodes[n.first[s]]);
                }
                if (hit != 0 && (hit & (hit - 1)) == 0) {  // one slot: nothing to order
                    const int s = __builtin_ctz(unsigned(hit));
                    cur = {n.first[s], n.count[s], entry[s]};
                    continue;
                }
                top += far_to_near(n, hit, entry, stack + top);
            }
            // The nearest slot left that does not start beyond tmax.
            more = false;
            while (top > 0 && !more) {
                cur = stack[--top];
                more = cur.entry <= widen(tmax);
            }
        }
    }
    counters.box_tests += boxes;
}

}  // namespace detail

}  // namespace dr
