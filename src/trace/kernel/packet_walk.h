#pragma once
// Kernel-private: packets of coherent rays, up to eight rays (a camera's neighbouring pixels, or
// their shadow rays towards a sun) walking the trace tree together, a ray per AVX lane, so that
// they share each node's memory and every traversal decision. Each ray's answer is the one it
// gets alone, bit for bit: a ray takes part in a slot only where its own slab test (slab.h, the
// same IEEE operations) enters it, within its own best hit, its leaves are tested by it alone as
// the single-ray walks test them, and ties go to closer(). One test of all eight slots against
// the packet's bounds (frustum_slots) first skips the slots that no ray can enter. Compiled for
// AVX2 and AVX-512; a ray's leaf tests are in the instruction set's triangle lanes.
#include <immintrin.h>

#include <algorithm>
#include <cmath>
#include <glm/glm.hpp>
#include <limits>
#include <new>

#include "trace/kernel/lanes_avx.h"
#include "trace/kernel/slab.h"
#include "trace/kernel/triangle_filter.h"
#include "trace/kernel/walk.h"
#include "trace/kernels.h"

namespace dr::kernel {
namespace {

// The rays' BoxRay constants, a lane each. Lanes past the packet's rays repeat ray 0 and never
// take part.
struct PacketRays : SlabRay<AvxLanes> {
    // The packet's bounds, broadcast: per axis the least and greatest origin and inverse
    // direction (of one sign), for a test of all eight slots at once (frustum_slots).
    __m256 origin_lo[3], origin_hi[3], inv_lo[3], inv_hi[3], tmin_lo;
    bool one_origin;  // origin_lo == origin_hi (a camera's rays)
    RowOffsets rows;  // shared: the rays' direction signs agree
};
static_assert(kRaysPerPacket == 8, "a ray per AVX lane");

// A slot that some of the rays enter: their lanes, and each ray's entry distance.
struct PacketSlot {
    float entry[kRaysPerPacket];
    uint32_t first, count;  // as WideEntry
    int lanes;
};

inline __m256 load_lanes(const float* x) {
    return _mm256_loadu_ps(x);
}

inline __m256 widen_lanes(__m256 t) {
    return _mm256_mul_ps(t, _mm256_set1_ps(1.f + 2.f * kGamma3));
}

inline bool all_lanes(__m256 mask) {
    return _mm256_movemask_ps(mask) == 0xff;
}

// A count per lane, added to for a mask of lanes at once (the box tests of each ray).
struct LaneCounts {
    __m256i counts;
    LaneCounts() : counts(_mm256_setzero_si256()) {}
    void add(int lanes, int n) {
        const __m256i bits = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
        const __m256i in =
            _mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32(lanes), bits), bits);
        counts = _mm256_add_epi32(counts, _mm256_and_si256(in, _mm256_set1_epi32(n)));
    }
    // Adds each lane's count to the box tests of its ray's counters, for the rays of `lanes`.
    void add_box_tests(int lanes, TraceCounters* counters) const {
        alignas(32) uint32_t c[kRaysPerPacket];
        _mm256_store_si256(reinterpret_cast<__m256i*>(c), counts);
        for (int m = lanes; m != 0; m &= m - 1) {
            const int i = __builtin_ctz(unsigned(m));
            counters[i].box_tests += c[i];
        }
    }
};

// The least of the lanes (none NaN).
inline float lanes_min(__m256 v) {
    __m128 m = _mm_min_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    m = _mm_min_ps(m, _mm_movehl_ps(m, m));
    return _mm_cvtss_f32(_mm_min_ss(m, _mm_shuffle_ps(m, m, 1)));
}

// slab_test of traverse.h on every lane, against the box with the given near and far planes.
inline int box_lanes(const PacketRays& r, const float near[3], const float far[3], __m256 tmax,
                     __m256& entry) {
    __m256 n[3], f[3], exit;
    for (int a = 0; a < 3; ++a) {
        n[a] = _mm256_set1_ps(near[a]);
        f[a] = _mm256_set1_ps(far[a]);
    }
    slab_lanes<AvxLanes>(r, n, f, tmax, entry, exit);
    return entered<AvxLanes>(entry, exit);
}

// The least and the greatest of (plane - o) * inv over the packet's bounds of o and inv, for the
// eight slots' planes: rounded subtraction and multiplication are monotone in each operand, so
// every ray's own rounded value lies between the two, and the extremes are at the corners (two
// of them when the rays share their origin).
template <bool OneOrigin>
inline void plane_distance_bounds(const PacketRays& r, int a, __m256 plane, __m256& lo,
                                  __m256& hi) {
    if constexpr (OneOrigin) {
        const __m256 d = _mm256_sub_ps(plane, r.origin_lo[a]);
        const __m256 p = _mm256_mul_ps(d, r.inv_lo[a]), q = _mm256_mul_ps(d, r.inv_hi[a]);
        lo = _mm256_min_ps(p, q);
        hi = _mm256_max_ps(p, q);
    } else {
        const __m256 d0 = _mm256_sub_ps(plane, r.origin_hi[a]);
        const __m256 d1 = _mm256_sub_ps(plane, r.origin_lo[a]);
        const __m256 p0 = _mm256_mul_ps(d0, r.inv_lo[a]), p1 = _mm256_mul_ps(d0, r.inv_hi[a]);
        const __m256 p2 = _mm256_mul_ps(d1, r.inv_lo[a]), p3 = _mm256_mul_ps(d1, r.inv_hi[a]);
        lo = _mm256_min_ps(_mm256_min_ps(p0, p1), _mm256_min_ps(p2, p3));
        hi = _mm256_max_ps(_mm256_max_ps(p0, p1), _mm256_max_ps(p2, p3));
    }
}

template <bool OneOrigin>
inline int frustum_slots_of(const WideNode& n, const PacketRays& r, float tmax_hi) {
    __m256 t0 = r.tmin_lo, t1 = _mm256_set1_ps(tmax_hi);
    for (int a = 0; a < 3; ++a) {
        __m256 tn, unused, tf;
        plane_distance_bounds<OneOrigin>(r, a, _mm256_load_ps(row_at(n, r.rows.near[a], 0)), tn,
                                         unused);
        plane_distance_bounds<OneOrigin>(r, a, _mm256_load_ps(row_at(n, r.rows.far[a], 0)), unused,
                                         tf);
        t0 = _mm256_max_ps(tn, t0);
        t1 = _mm256_min_ps(tf, t1);
    }
    return _mm256_movemask_ps(_mm256_cmp_ps(t0, widen_lanes(t1), _CMP_LE_OQ));
}

// The slots of n that some ray of the packet may enter: a superset of those its rays' own slab
// tests enter, so a slot outside it can be skipped for every ray. Each ray's entry and exit per
// axis lie within plane_distance_bounds; the test is the slab test's on the lower bounds of
// entries and the upper bounds of exits, and max, min and widen are monotone, so whenever a
// ray's own test passes, this one does. `tmax_hi` is the greatest tmax of the rays in play.
inline int frustum_slots(const WideNode& n, const PacketRays& r, float tmax_hi) {
    return r.one_origin ? frustum_slots_of<true>(n, r, tmax_hi)
                        : frustum_slots_of<false>(n, r, tmax_hi);
}

// The greatest of the lanes' tmax among `lanes`.
inline float greatest_tmax(const float* tmax, int lanes) {
    float t = -std::numeric_limits<float>::infinity();
    for (int m = lanes; m != 0; m &= m - 1) t = std::max(t, tmax[__builtin_ctz(unsigned(m))]);
    return t;
}

// on_slot(s, lanes_in, entry) for each slot s of n that some ray of `lanes` enters by its own slab
// test (lanes_in those rays, entry[i] ray i's entry distance), in slot order; frustum_slots skips
// the slots that none can enter, unused ones among them: their box is empty (+inf .. -inf), so
// the bound of their entry is +inf (the rays' inverse directions are finite and not zero). The
// loop runs over that mask's bits, not over the slots in use, so that it branches once per slot
// worth testing.
template <class OnSlot>
void for_entered_slots(const WideNode& n, const PacketRays& r, int lanes, const float* tmax,
                       OnSlot&& on_slot) {
    const __m256 t = load_lanes(tmax);
    for (int maybe = frustum_slots(n, r, greatest_tmax(tmax, lanes)); maybe != 0;
         maybe &= maybe - 1) {
        const int s = __builtin_ctz(unsigned(maybe));
        float near[3], far[3];
        for (int a = 0; a < 3; ++a) {
            near[a] = row_at(n, r.rows.near[a], s)[0];
            far[a] = row_at(n, r.rows.far[a], s)[0];
        }
        __m256 entry;
        const int hit = box_lanes(r, near, far, t, entry) & lanes;
        if (hit == 0) continue;
        float entries[kRaysPerPacket];
        _mm256_storeu_ps(entries, entry);
        on_slot(s, hit, entries);
    }
}

// Tests the slots of node n against the rays of `lanes`; returns how many any ray entered, in
// `out`, nearest (by the entry of the lowest ray that entered) first.
inline int test_node(const WideNode& n, const PacketRays& r, int lanes, const float* tmax,
                     PacketSlot* out) {
    int k = 0;
    for_entered_slots(n, r, lanes, tmax, [&](int s, int hit, const float* entry) {
        PacketSlot e;
        std::copy(entry, entry + kRaysPerPacket, e.entry);
        e.first = n.first[s];
        e.count = n.count[s];
        e.lanes = hit;
        const float key = e.entry[__builtin_ctz(unsigned(hit))];
        int j = k++;
        for (; j > 0 && out[j - 1].entry[__builtin_ctz(unsigned(out[j - 1].lanes))] > key; --j)
            out[j] = out[j - 1];
        out[j] = e;
    });
    return k;
}

// The lanes whose entry does not lie beyond their widened tmax.
inline int lanes_entering(const float* entry, const float* tmax) {
    return _mm256_movemask_ps(
        _mm256_cmp_ps(load_lanes(entry), widen_lanes(load_lanes(tmax)), _CMP_LE_OQ));
}

// The packet's walk from the root, which the rays of `lanes` enter: a slot is visited for the rays
// whose own slab tests enter it, nearest first, and popped for those whose best hit so far does
// not lie before its entry, as walk_closest does for one ray. test_leaf(first, count, lanes)
// tests a leaf slot's triangles for those rays and keeps tmax[i] = ray i's best t.
template <class TestLeaf>
[[gnu::always_inline]] inline void walk_packet(const MeshTraceTree& tree, const PacketRays& r,
                                               int lanes, const float* tmax, TestLeaf& test_leaf,
                                               TraceCounters* counters) {
    PacketSlot stack[kWideStack];
    int top = 0;
    PacketSlot cur;
    cur.first = 0;
    cur.count = 0;
    cur.lanes = lanes;
    LaneCounts boxes;
    for (;;) {
        if (cur.count > 0) {
            test_leaf(cur.first, cur.count, cur.lanes);
        } else {
            const WideNode& n = tree.wide.nodes[cur.first];
            PacketSlot entered[kWidth];
            boxes.add(cur.lanes, used<AvxLanes>(n));
            const int k = test_node(n, r, cur.lanes, tmax, entered);
            for (int j = k - 1; j >= 0; --j) {
                prefetch_slot(tree, entered[j].first, entered[j].count);
                if (j > 0) stack[top++] = entered[j];
            }
            if (k > 0) {
                cur = entered[0];
                continue;
            }
        }
        // The nearest slot left that some ray still enters within its best hit.
        cur.lanes = 0;
        while (top > 0 && cur.lanes == 0) {
            cur = stack[--top];
            cur.lanes &= lanes_entering(cur.entry, tmax);
        }
        if (cur.lanes == 0) break;
    }
    boxes.add_box_tests(lanes, counters);
}

// The lanes of a packet: each ray's BoxRay constants in lanes, and what the walk needs of them.
struct PacketSetup {
    alignas(32) float lane[7][kRaysPerPacket];  // origin, direction, tmin
    float tmax[kRaysPerPacket];
    int valid;         // the packet's rays
    bool negative[3];  // the rays' shared direction signs (BoxRay::neg)
};

// How far apart, as a fraction of the tree's diagonal, the origins of rays that walk together may
// lie: beyond it the packet's bounds admit most slots, and the rays go one by one (the choice is
// measured in docs/performance.md).
inline constexpr float kPacketSpread = 1.f / 32.f;

// Loads the rays into lanes (lanes past n repeat ray 0), with tmax_of(i) as ray i's tmax, and
// makes r's box-test constants; false when the rays cannot share a walk: frustum_slots needs
// finite origins within kPacketSpread of each other, one sign per axis of the direction, and
// inverse directions finite and not zero.
template <class TmaxOf>
bool set_up_boxes(const MeshTraceTree& tree, const Ray* rays, int n, const TmaxOf& tmax_of,
                  PacketSetup& p, PacketRays& r) {
    for (int i = 0; i < kRaysPerPacket; ++i) {
        const int from = i < n ? i : 0;
        const Ray& ray = rays[from];
        for (int a = 0; a < 3; ++a) {
            p.lane[a][i] = ray.origin[a];
            p.lane[3 + a][i] = ray.dir[a];
        }
        p.lane[6][i] = ray.tmin;
        p.tmax[i] = tmax_of(from);
    }
    p.valid = (1 << n) - 1;
    const __m256 magnitude = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
    const __m256 largest = _mm256_set1_ps(std::numeric_limits<float>::max());
    r.one_origin = true;
    glm::vec3 spread;
    for (int a = 0; a < 3; ++a) {
        r.origin[a] = _mm256_load_ps(p.lane[a]);
        if (!all_lanes(_mm256_cmp_ps(_mm256_and_ps(r.origin[a], magnitude), largest, _CMP_LE_OQ)))
            return false;  // not finite
        r.origin_lo[a] = _mm256_set1_ps(lanes_min(r.origin[a]));
        r.origin_hi[a] =
            _mm256_set1_ps(-lanes_min(_mm256_sub_ps(_mm256_setzero_ps(), r.origin[a])));
        spread[a] = _mm256_cvtss_f32(_mm256_sub_ps(r.origin_hi[a], r.origin_lo[a]));
        r.one_origin = r.one_origin && spread[a] == 0.f;
        // 1 / d per lane, rounded once as BoxRay's scalar division is.
        r.inv_dir[a] = _mm256_div_ps(_mm256_set1_ps(1.f), _mm256_load_ps(p.lane[3 + a]));
        const int neg = _mm256_movemask_ps(r.inv_dir[a]);  // std::signbit, as BoxRay::neg
        const __m256 size = _mm256_and_ps(r.inv_dir[a], magnitude);
        if ((neg != 0 && neg != 0xff) ||
            !all_lanes(_mm256_and_ps(_mm256_cmp_ps(size, largest, _CMP_LE_OQ),
                                     _mm256_cmp_ps(size, _mm256_setzero_ps(), _CMP_GT_OQ))))
            return false;
        p.negative[a] = neg != 0;
        r.inv_lo[a] = _mm256_set1_ps(lanes_min(r.inv_dir[a]));
        r.inv_hi[a] = _mm256_set1_ps(-lanes_min(_mm256_sub_ps(_mm256_setzero_ps(), r.inv_dir[a])));
    }
    const glm::vec3 diagonal = tree.wide.root_box.extent();
    if (!r.one_origin &&
        !(glm::dot(spread, spread) <= kPacketSpread * kPacketSpread * glm::dot(diagonal, diagonal)))
        return false;
    r.tmin = _mm256_load_ps(p.lane[6]);
    if (!all_lanes(_mm256_cmp_ps(r.tmin, r.tmin, _CMP_EQ_OQ))) return false;  // a NaN
    r.tmin_lo = _mm256_set1_ps(lanes_min(r.tmin));
    r.rows = row_offsets(p.negative);
    return true;
}

// The lanes that enter the tree's root box; counts that box test for each of the packet's rays.
inline int enter_root_lanes(const MeshTraceTree& tree, const PacketRays& r, const PacketSetup& p,
                            TraceCounters* counters) {
    for (int m = p.valid; m != 0; m &= m - 1) counters[__builtin_ctz(unsigned(m))].box_tests += 1;
    const Aabb& root = tree.wide.root_box;
    float near[3], far[3];
    for (int a = 0; a < 3; ++a) {
        near[a] = p.negative[a] ? root.max[a] : root.min[a];
        far[a] = p.negative[a] ? root.min[a] : root.max[a];
    }
    __m256 entry;
    return box_lanes(r, near, far, load_lanes(p.tmax), entry) & p.valid;
}

// The triangle tests' constants of the rays of `lanes`, each ray its own (ShearedRay, and its
// PacketRay for the leaves' packets), made only for the rays that enter the tree.
template <class Lanes>
class LeafRays {
  public:
    [[gnu::always_inline]] LeafRays(const Ray* rays, int lanes) {
        for (int m = lanes; m != 0; m &= m - 1) {
            const int i = __builtin_ctz(unsigned(m));
            new (&sheared()[i]) ShearedRay(rays[i]);
            new (&packet_rays()[i]) PacketRay<Lanes>(sheared()[i]);
        }
    }
    ShearedRay* sheared() { return reinterpret_cast<ShearedRay*>(sheared_); }
    const ShearedRay* sheared() const { return reinterpret_cast<const ShearedRay*>(sheared_); }
    PacketRay<Lanes>* packet_rays() { return reinterpret_cast<PacketRay<Lanes>*>(packet_); }
    const PacketRay<Lanes>* packet_rays() const {
        return reinterpret_cast<const PacketRay<Lanes>*>(packet_);
    }

  private:
    alignas(ShearedRay) unsigned char sheared_[kRaysPerPacket][sizeof(ShearedRay)];
    alignas(
        alignof(PacketRay<Lanes>)) unsigned char packet_[kRaysPerPacket][sizeof(PacketRay<Lanes>)];
};

// closest_hit_packet's walk, with leaves tested in `Lanes`; false (and nothing traced) when the
// rays cannot share one.
template <class Lanes, class HitT, class Take>
[[gnu::always_inline]] inline bool closest_hit_packet_in(const MeshTraceTree& tree, const Ray* rays,
                                                         int n, HitT* best, Take& take,
                                                         TraceCounters* counters) {
    PacketSetup p;
    PacketRays r;
    if (!set_up_boxes(
            tree, rays, n, [best](int i) { return best[i].t; }, p, r))
        return false;
    const int lanes = enter_root_lanes(tree, r, p, counters);
    if (lanes == 0) return true;
    const LeafRays<Lanes> leaf(rays, lanes);
    const ShearedRay* sheared = leaf.sheared();
    const PacketRay<Lanes>* leaf_rays = leaf.packet_rays();
    // Each ray by itself against a leaf's triangles, as closest_hit tests it.
    auto test_leaf = [&](uint32_t first, uint32_t count, int leaf_lanes)
        __attribute__((always_inline)) {
        for (int m = leaf_lanes; m != 0; m &= m - 1) {
            const int i = __builtin_ctz(unsigned(m));
            counters[i].tri_tests += count;
            for_candidates<PacketFilter::line>(
                tree, leaf_rays[i], first, count, [&](const TrianglePacket& q, int j) {
                    TriangleHit th;
                    if (intersect_lane(sheared[i], q, j, best[i].t, th)) {
                        take(i, q, j, th, best[i]);
                        p.tmax[i] = best[i].t;
                    }
                    return false;
                });
        }
    };
    walk_packet(tree, r, lanes, p.tmax, test_leaf, counters);
    return true;
}

// Any hit's walk for a packet, as walk_any's for one ray: tmax is fixed, so slots keep no
// entries; the lowest slot that some ray enters is visited next and the others are pushed.
// test_leaf(first, count, lanes) returns the lanes whose rays a leaf blocks; a blocked ray takes
// part in nothing after. Returns the lanes blocked.
template <class TestLeaf>
[[gnu::always_inline]] inline int walk_packet_any(const MeshTraceTree& tree, const PacketRays& r,
                                                  int lanes, const float* tmax, TestLeaf& test_leaf,
                                                  TraceCounters* counters) {
    struct Ref {
        uint32_t first, count;  // as SlotRef
        int lanes;
    };
    Ref stack[kWideStack];
    int top = 0;
    Ref cur{0, 0, lanes};
    int blocked = 0;
    LaneCounts boxes;
    for (;;) {
        const int live = cur.lanes & ~blocked;
        if (live != 0 && cur.count > 0) {
            blocked |= test_leaf(cur.first, cur.count, live);
            if ((lanes & ~blocked) == 0) break;
        } else if (live != 0) {
            const WideNode& n = tree.wide.nodes[cur.first];
            boxes.add(live, used<AvxLanes>(n));
            Ref next{0, 0, 0};
            for_entered_slots(n, r, live, tmax, [&](int s, int hit, const float*) {
                const Ref e{n.first[s], n.count[s], hit};
                prefetch_slot(tree, e.first, e.count);
                if (next.lanes == 0)
                    next = e;
                else
                    stack[top++] = e;
            });
            if (next.lanes != 0) {
                cur = next;
                continue;
            }
        }
        if (top == 0) break;
        cur = stack[--top];
    }
    boxes.add_box_tests(lanes, counters);
    return blocked;
}

// any_hit_packet's walk, with leaves tested in `Lanes`; false (and nothing traced) when the rays
// cannot share one.
template <class Lanes>
[[gnu::always_inline]] inline bool any_hit_packet_in(const MeshTraceTree& tree, const Ray* rays,
                                                     int n, bool* blocked, TraceCounters* counters,
                                                     OccluderCache* cache) {
    PacketSetup p;
    PacketRays r;
    if (!set_up_boxes(
            tree, rays, n, [rays](int i) { return rays[i].tmax; }, p, r))
        return false;
    for (int i = 0; i < n; ++i) blocked[i] = false;
    const int lanes = enter_root_lanes(tree, r, p, counters);
    if (lanes == 0) return true;
    const LeafRays<Lanes> leaf(rays, lanes);
    const ShearedRay* sheared = leaf.sheared();
    const PacketRay<Lanes>* leaf_rays = leaf.packet_rays();
    // The leaf that blocked each ray (for the cache).
    uint32_t blocker_first[kRaysPerPacket] = {}, blocker_count[kRaysPerPacket] = {};
    // Each ray by itself against a leaf's triangles, as any_hit tests it (and counts: up to the
    // triangle that blocks).
    auto test_leaf = [&](uint32_t first, uint32_t count, int leaf_lanes)
        __attribute__((always_inline)) {
        int now = 0;
        for (int m = leaf_lanes; m != 0; m &= m - 1) {
            const int i = __builtin_ctz(unsigned(m));
            uint32_t at = count;
            const bool hit = for_candidates<PacketFilter::line_and_behind>(
                tree, leaf_rays[i], first, count, [&](const TrianglePacket& q, int j) {
                    TriangleHit th;
                    if (!intersect_lane(sheared[i], q, j, p.tmax[i], th)) return false;
                    at = uint32_t(&q - &tree.packets[first]) * kPacketLanes + uint32_t(j) + 1;
                    return true;
                });
            counters[i].tri_tests += at;
            if (hit) {
                now |= 1 << i;
                blocker_first[i] = first;
                blocker_count[i] = count;
            }
        }
        return now;
    };
    int done = 0;
    // Each ray first tests the leaf that blocked the last ray before the packet.
    if (cache && cache->tree == tree.id && tree.id != 0)
        done = test_leaf(cache->first, cache->count, lanes);
    if (lanes & ~done) done |= walk_packet_any(tree, r, lanes & ~done, p.tmax, test_leaf, counters);
    for (int m = done; m != 0; m &= m - 1) blocked[__builtin_ctz(unsigned(m))] = true;
    // Left as one ray after another would leave it: with the leaf that blocked the last ray, or
    // empty when that ray is free.
    if (cache) {
        if (blocked[n - 1])
            *cache = {tree.id, blocker_first[n - 1], blocker_count[n - 1]};
        else
            cache->tree = 0;
    }
    return true;
}

// The packet entries of an instruction set's traits (entry_points.h), with leaves tested in
// Tri's lanes.
template <class Tri>
struct PacketWalks {
    static bool closest_together(const MeshTraceTree& tree, const Ray* rays, int n, uint32_t inst,
                                 SceneHit* best, HitLane* at, TraceCounters* counters) {
        auto take = [&](int i, const TrianglePacket& q, int lane, const TriangleHit& th,
                        SceneHit& h) { take_closer(inst, q, lane, th, h, at[i]); };
        return closest_hit_packet_in<Tri>(tree, rays, n, best, take, counters);
    }
    static bool any_together(const MeshTraceTree& tree, const Ray* rays, int n, bool* blocked,
                             TraceCounters* counters, OccluderCache* cache) {
        return any_hit_packet_in<Tri>(tree, rays, n, blocked, counters, cache);
    }
};

}  // namespace
}  // namespace dr::kernel
