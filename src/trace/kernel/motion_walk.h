#pragma once
// Kernel-private: one ray's walks of a motion trace tree (trace/motion_trace_tree.h) at a time,
// closest hit and any hit, generic over an instruction set's traits as walk.h's are. A slot's box
// at the ray's time is its two steps' boxes interpolated with lerp_step and widened (below); a
// leaf's triangles are its two steps' packets interpolated with lerp_step into packets on the
// stack, tested by the static packet filter and watertight test unchanged. So every instruction
// set, and brute force over the triangles interpolated by lerp_step, decide every triangle alike.
//
// Why the widened box holds the interpolated triangle, for every rounding. Along one axis let lo0,
// lo1 be a slot's lower bounds at the segment's two steps, p0, p1 a vertex of one of its
// triangles (lo0 <= p0, lo1 <= p1), M >= max(|lo0|, |lo1|, |hi0|, |hi1|) >= max(|p0|, |p1|) and
// u = 2^-24. Exactly, lo0 + f (lo1 - lo0) <= p0 + f (p1 - p0) for f in [0, 1]. lerp_step rounds
// three times: d = (b - a)(1 + e1), m = f d (1 + e2) + g with |g| <= 2^-150 (underflow),
// r = (a + m)(1 + e3), |e| <= u; with |b - a| <= 2M and |a + m| <= M (1 + 4.01u), r is within
// 4.01uM + 1.01uM + 2^-150 <= 5.02uM + 2^-149 of the exact point. Box and vertex together: within
// 10.04uM + 2^-148 of the exact order. The box is widened by w = M 2^-20 = 16uM (a power of two:
// exact, M >= 2^-100 keeps it normal), and lo - w rounds by at most u |lo - w| <= 1.01uM, leaving
// 14.99uM - 10.04uM > 2^-148 to spare. Upper bounds likewise. The slab test then treats the
// widened box as walk.h treats a static one, whose triangles lie in it. Unused slots (the empty
// box: inf - inf is NaN) are masked out by their step-0 rows.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "geom/motion_time.h"
#include "geom/triangle.h"
#include "trace/hit.h"
#include "trace/kernel/slab.h"
#include "trace/kernel/triangle_filter.h"
#include "trace/kernel/walk.h"
#include "trace/motion_trace_tree.h"

namespace dr::kernel {
namespace {

inline constexpr float kLerpWidening = 0x1p-20f;  // 16u, see above
inline constexpr float kLerpFloor = 0x1p-100f;    // the least M

// NodeRay's constants with the time's fraction, and per axis the sign that turns the widening
// outwards on the near plane (+1 when it is lo) and the far one.
template <class Box>
struct MotionNodeRay : NodeRay<Box> {
    using V = typename Box::V;
    V f, outward[3], floor, widening;
    MotionNodeRay(const BoxRay& r, float fraction) : NodeRay<Box>(r) {
        Box::splat(fraction, f);
        for (int a = 0; a < 3; ++a) Box::splat(r.neg[a] ? -1.f : 1.f, outward[a]);
        Box::splat(kLerpFloor, floor);
        Box::splat(kLerpWidening, widening);
    }
};

inline const float* step_row(const StepSlots& s, uint32_t offset, int g) {
    return reinterpret_cast<const float*>(reinterpret_cast<const char*>(&s) + offset) + g;
}
static_assert(offsetof(StepSlots, lo) == offsetof(WideNode, lo) &&
                  offsetof(StepSlots, hi) == offsetof(WideNode, hi),
              "a wide node's row offsets name a step's rows too");

// The near and far planes of slots [g, g + Box::kLanes) at the ray's time, widened outwards.
template <class Box>
[[gnu::always_inline]] inline void motion_planes(const StepSlots& s0, const StepSlots& s1,
                                                 const MotionNodeRay<Box>& r, int g,
                                                 typename Box::V (&near)[3],
                                                 typename Box::V (&far)[3]) {
    using V = typename Box::V;
    for (int a = 0; a < 3; ++a) {
        V n0, n1, f0, f1;
        Box::load(step_row(s0, r.rows.near[a], g), n0);
        Box::load(step_row(s1, r.rows.near[a], g), n1);
        Box::load(step_row(s0, r.rows.far[a], g), f0);
        Box::load(step_row(s1, r.rows.far[a], g), f1);
        V mn0, mn1, mf0, mf1, m;
        Box::magnitude(n0, mn0);
        Box::magnitude(n1, mn1);
        Box::magnitude(f0, mf0);
        Box::magnitude(f1, mf1);
        Box::max(mn0, mn1, mn0);
        Box::max(mf0, mf1, mf0);
        Box::max(mn0, mf0, m);
        Box::max(m, r.floor, m);
        const V w = m * r.widening * r.outward[a];
        near[a] = (n0 + r.f * (n1 - n0)) - w;
        far[a] = (f0 + r.f * (f1 - f0)) + w;
    }
}

// test_node's decisions on the slots at the ray's time; `used` gets the slots in use.
template <class Box, bool Entries>
[[gnu::always_inline]] inline int test_motion_node(const StepSlots& s0, const StepSlots& s1,
                                                   const MotionNodeRay<Box>& r, float tmax,
                                                   float* entry, int* ahead, int& used) {
    using V = typename Box::V;
    V t1;
    Box::splat(tmax, t1);
    int hit = 0;
    used = 0;
    if (ahead) *ahead = 0;
    for (int g = 0; g < kWidth; g += Box::kLanes) {
        V near[3], far[3], t0, exit, lo, hi;
        motion_planes<Box>(s0, s1, r, g, near, far);
        slab_lanes<Box>(r, near, far, t1, t0, exit);
        Box::load(s0.lo[0] + g, lo);
        Box::load(s0.hi[0] + g, hi);
        const int in_use = Box::le_bits(lo, hi);
        used |= in_use << g;
        if constexpr (Entries) Box::store(t0, entry + g);
        hit |= (entered<Box>(t0, exit) & in_use) << g;
        if (ahead) *ahead |= Box::gt_bits(t0, r.tmin) << g;
    }
    return hit;
}

// The root's box at the ray's time, widened as motion_planes widens (one scalar box).
inline Node motion_root(const MotionTraceTree& tree, const StepTime& st) {
    const Aabb& b0 = tree.node_steps[size_t(st.segment)];
    const Aabb& b1 = tree.node_steps[size_t(st.segment) + 1];
    Node n{};
    for (int a = 0; a < 3; ++a) {
        float m = std::max(std::max(std::abs(b0.min[a]), std::abs(b1.min[a])),
                           std::max(std::abs(b0.max[a]), std::abs(b1.max[a])));
        m = std::max(m, kLerpFloor);
        const float w = m * kLerpWidening;
        n.min[a] = lerp_step(b0.min[a], b1.min[a], st.f) - w;
        n.max[a] = lerp_step(b0.max[a], b1.max[a], st.f) + w;
    }
    return n;
}

inline bool enter_motion_root(const MotionTraceTree& tree, const BoxRay& ray, const StepTime& st,
                              float tmax, float& entry, TraceCounters& counters) {
    if (tree.empty()) return false;
    counters.box_tests += 1;
    return slab_test(motion_root(tree, st), ray, tmax, entry);
}

// Asks for what a slot's visit reads at the segment: a node's two step rows and its children's
// ids, or a leaf's first packet at both steps.
[[gnu::always_inline]] inline void prefetch_motion_slot(const MotionTraceTree& tree, uint32_t first,
                                                        uint32_t count, int segment) {
    if ((count & ~kEntersAhead) > 0) {
        const char* p = reinterpret_cast<const char*>(tree.packet_at(first, segment));
        for (size_t line = 0; line < 2 * sizeof(TrianglePacket); line += 64)
            __builtin_prefetch(p + line, 0, 3);
    } else {
        const char* p = reinterpret_cast<const char*>(tree.slots_at(first, segment));
        for (size_t line = 0; line < 2 * sizeof(StepSlots); line += 64)
            __builtin_prefetch(p + line, 0, 3);
        __builtin_prefetch(&tree.wide.nodes[first].first[0], 0, 3);
    }
}

// Packets [first, first + n) of the tree at the time into `out`, lerp_step on every float.
[[gnu::always_inline]] inline void lerp_packets(const MotionTraceTree& tree, uint32_t first, int n,
                                                const StepTime& st, TrianglePacket* out) {
    for (int j = 0; j < n; ++j) {
        const TrianglePacket& a = *tree.packet_at(first + uint32_t(j), st.segment);
        const TrianglePacket& b = (&a)[1];
        for (int v = 0; v < 3; ++v)
            for (int ax = 0; ax < 3; ++ax)
                for (int k = 0; k < kPacketLanes; ++k)
                    out[j].p[v][ax][k] = lerp_step(a.p[v][ax][k], b.p[v][ax][k], st.f);
        for (int k = 0; k < kPacketLanes; ++k) out[j].prim[k] = a.prim[k];
    }
}

// for_candidates over a leaf's triangles at the time: two packets at a time are interpolated,
// then tested Lanes::kLanes at a time. on_lane(packet, lane, at) gets the interpolated packet and
// the tree's packet at the segment's first step (where the hit's normal is read from).
template <PacketFilter Filter, class Lanes, class OnLane>
[[gnu::always_inline]] inline bool for_motion_candidates(const MotionTraceTree& tree,
                                                         const PacketRay<Lanes>& pr,
                                                         const StepTime& st, uint32_t first,
                                                         uint32_t count, OnLane&& on_lane) {
    constexpr int step = Lanes::kLanes;
    constexpr uint32_t chunk = 2 * kPacketLanes;
    TrianglePacket local[2];
    for (uint32_t k0 = 0; k0 < count; k0 += chunk) {
        const uint32_t p0 = first + k0 / kPacketLanes;
        lerp_packets(tree, p0, count - k0 > kPacketLanes ? 2 : 1, st, local);
        const uint32_t end = count - k0 < chunk ? count : k0 + chunk;
        for (uint32_t k = k0; k < end; k += step) {
            const uint32_t in = (k - k0) / kPacketLanes;
            const TrianglePacket* p = &local[in];
            const int from = int(k % kPacketLanes);
            const int valid = valid_lanes(k, count, step);
            const auto rows = Lanes::rows(p, from, count - k);
            for (int m = candidate_lanes<Filter, Lanes>(rows, pr, valid); m != 0; m &= m - 1) {
                const int lane = from + __builtin_ctz(unsigned(m));  // past 7 in the next packet
                const uint32_t q = in + uint32_t(lane / kPacketLanes);
                if (on_lane(local[q], lane % kPacketLanes, tree.packet_at(p0 + q, st.segment)))
                    return true;
            }
        }
    }
    return false;
}

// Pushes the slots of `hit`, nearest on top, as push_nearest_last.
[[gnu::always_inline]] inline int push_motion_nearest_last(const MotionTraceTree& tree,
                                                           const WideNode& n, int hit,
                                                           const float entry[kWidth], int segment,
                                                           WideEntry* out) {
    int k = 0;
    for (int m = hit; m != 0; m &= m - 1) {
        const int s = __builtin_ctz(unsigned(m));
        const WideEntry e{n.first[s], n.count[s], entry[s]};
        prefetch_motion_slot(tree, e.first, e.count, segment);
        int j = k++;
        for (; j > 0 && out[j - 1].entry < e.entry; --j) out[j] = out[j - 1];
        out[j] = e;
    }
    return k;
}

// walk_closest's walk at the time.
template <class Isa, class TestLeaf>
[[gnu::always_inline]] inline void walk_motion_closest(const MotionTraceTree& tree,
                                                       const BoxRay& br, const StepTime& st,
                                                       float root_entry, const float& tmax,
                                                       TestLeaf&& test_leaf,
                                                       TraceCounters& counters) {
    using Box = typename Isa::Box;
    uint64_t boxes = 0;
    const MotionNodeRay<Box> ray(br, st.f);
    WideEntry stack[kWideStack];
    int top = 0;
    WideEntry cur{0, 0, root_entry};
    for (bool more = true; more;) {
        if (cur.count > 0) {
            test_leaf(cur.first, cur.count);
        } else {
            const WideNode& n = tree.wide.nodes[cur.first];
            const StepSlots* s = tree.slots_at(cur.first, st.segment);
            float entry[kWidth];
            int used;
            const int hit =
                test_motion_node<Box, true>(s[0], s[1], ray, tmax, entry, nullptr, used);
            boxes += uint64_t(Box::count(unsigned(used)));
            if (hit != 0 && (hit & (hit - 1)) == 0) {
                const int k = __builtin_ctz(unsigned(hit));
                cur = {n.first[k], n.count[k], entry[k]};
                prefetch_motion_slot(tree, cur.first, cur.count, st.segment);
                continue;
            }
            top += push_motion_nearest_last(tree, n, hit, entry, st.segment, stack + top);
        }
        more = false;
        while (top > 0 && !more) {
            cur = stack[--top];
            more = cur.entry <= widen(tmax);
        }
    }
    counters.box_tests += boxes;
}

// walk_any's walk at the time (no occluder cache).
template <class Isa, class TestLeaf>
[[gnu::always_inline]] inline void walk_motion_any(const MotionTraceTree& tree, const BoxRay& br,
                                                   const StepTime& st, float tmax,
                                                   TestLeaf&& test_leaf, TraceCounters& counters) {
    using Box = typename Isa::Box;
    uint64_t boxes = 0;
    const MotionNodeRay<Box> ray(br, st.f);
    SlotRef stack[kWideStack];
    int top = 0;
    SlotRef cur{0, 0};
    for (;;) {
        if (cur.count > 0) {
            if (test_leaf(cur.first, cur.count)) break;
        } else {
            const WideNode& n = tree.wide.nodes[cur.first];
            const StepSlots* s = tree.slots_at(cur.first, st.segment);
            int ahead, used;
            const int hit =
                test_motion_node<Box, false>(s[0], s[1], ray, tmax, nullptr, &ahead, used);
            boxes += uint64_t(Box::count(unsigned(used)));
            if (hit != 0) {
                const int k = __builtin_ctz(unsigned(hit));
                cur = {n.first[k], mark_entered_ahead(n.count[k], ahead >> k)};
                prefetch_motion_slot(tree, cur.first, cur.count, st.segment);
                for (int m = hit & (hit - 1); m != 0; m &= m - 1) {
                    const int j = __builtin_ctz(unsigned(m));
                    const SlotRef e{n.first[j], mark_entered_ahead(n.count[j], ahead >> j)};
                    prefetch_motion_slot(tree, e.first, e.count, st.segment);
                    stack[top++] = e;
                }
                continue;
            }
        }
        if (top == 0) break;
        cur = stack[--top];
    }
    counters.box_tests += boxes;
}

// The table's closest_at: as closest (entry_points.h) at the ray's time.
template <class Isa>
void motion_closest(const MotionTraceTree& tree, const Ray& ray, float time, uint32_t inst,
                    SceneHit& best, HitLane& at, TraceCounters& counters) {
    using Tri = typename Isa::Tri;
    if (tree.empty()) return;
    const StepTime st = step_time(time, tree.steps);
    const BoxRay br(ray);
    float root_entry;
    if (!enter_motion_root(tree, br, st, best.t, root_entry, counters)) return;
    const ShearedRay sr(ray);
    const PacketRay<Tri> pr(sr);
    uint64_t tris = 0;
    auto test_leaf = [&](uint32_t first, uint32_t count) __attribute__((always_inline)) {
        tris += count;
        for_motion_candidates<PacketFilter::line>(
            tree, pr, st, first, count,
            [&](const TrianglePacket& p, int lane, const TrianglePacket* stored) {
                TriangleHit th;
                if (intersect_lane(sr, p, lane, best.t, th) &&
                    closer(th.t, inst, p.prim[lane], best)) {
                    best = {th.t, inst, p.prim[lane], th.u, th.v};
                    at = {stored, lane};
                }
                return false;
            });
    };
    walk_motion_closest<Isa>(tree, br, st, root_entry, best.t, test_leaf, counters);
    counters.tri_tests += tris;
}

// The table's any_at; counts a leaf's triangles up to the one that blocks, as any does.
template <class Isa>
bool motion_any(const MotionTraceTree& tree, const Ray& ray, float time, TraceCounters& counters) {
    using Tri = typename Isa::Tri;
    if (tree.empty()) return false;
    const StepTime st = step_time(time, tree.steps);
    const BoxRay br(ray);
    float root_entry;
    if (!enter_motion_root(tree, br, st, ray.tmax, root_entry, counters)) return false;
    const ShearedRay sr(ray);
    const PacketRay<Tri> pr(sr);
    uint64_t tris = 0;
    bool blocked = false;
    auto test_leaf = [&](uint32_t first, uint32_t flagged) __attribute__((always_inline)) {
        const uint32_t count = flagged & ~kEntersAhead;
        uint32_t at = count;
        auto on_lane = [&](const TrianglePacket& p, int lane, const TrianglePacket* stored) {
            TriangleHit th;
            if (!intersect_lane(sr, p, lane, ray.tmax, th)) return false;
            at = uint32_t(stored - tree.packet_at(first, st.segment)) / uint32_t(tree.steps) *
                     kPacketLanes +
                 uint32_t(lane) + 1;
            return true;
        };
        // Every interpolated triangle lies in the widened box, so a leaf entered beyond the
        // origin has none behind it (walk.h's kEntersAhead).
        if (flagged & kEntersAhead)
            blocked =
                for_motion_candidates<PacketFilter::line>(tree, pr, st, first, count, on_lane);
        else
            blocked = for_motion_candidates<PacketFilter::line_and_behind>(tree, pr, st, first,
                                                                           count, on_lane);
        tris += at;
        return blocked;
    };
    walk_motion_any<Isa>(tree, br, st, ray.tmax, test_leaf, counters);
    counters.tri_tests += tris;
    return blocked;
}

// Rays with their own times walk one after another: each reads its own two steps of every node,
// so a packet shares only the node ids. Returns 0, as a packet entry that walked none together.
template <class Isa>
int motion_closest_packet(const MotionTraceTree& tree, const Ray* rays, const float* times, int n,
                          uint32_t inst, SceneHit* best, HitLane* at, TraceCounters* counters) {
    for (int i = 0; i < n; ++i)
        motion_closest<Isa>(tree, rays[i], times[i], inst, best[i], at[i], counters[i]);
    return 0;
}

template <class Isa>
int motion_any_packet(const MotionTraceTree& tree, const Ray* rays, const float* times, int n,
                      bool* blocked, TraceCounters* counters) {
    for (int i = 0; i < n; ++i) blocked[i] = motion_any<Isa>(tree, rays[i], times[i], counters[i]);
    return 0;
}

}  // namespace
}  // namespace dr::kernel
