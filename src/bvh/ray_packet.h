#pragma once
// Closest hit for a packet of coherent rays: up to eight rays that share an origin (a camera's
// neighbouring pixels) walk the trace tree together, a ray per AVX lane, so that they share each
// node's memory and every traversal decision. Each ray's answer is the one closest_hit gives it,
// bit for bit: a ray takes part in a slot only where its own slab test (traverse.h's, the same
// IEEE operations) enters it, its leaves are tested by it alone as closest_hit tests them, and
// ties go to the caller's closer(). One test of all eight slots against the packet's bounds
// (frustum_slots) first skips the slots that no ray can enter.
//
// W1 and twist frame 19, 512x512 primary rays on one thread, alternating 21 times (medians):
// single rays 17.8 and 11.6 ms, packets 16.1 and 9.2 ms, Embree's rtcIntersect1 20.6 and 15.2.
#include <immintrin.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <new>

#include "base/simd_target.h"
#include "bvh/mesh_bvh.h"
#include "bvh/simd_isa.h"

namespace dr {

inline constexpr int kRaysPerPacket = 8;

namespace detail {

// The rays' BoxRay constants, a lane each. Lanes past the packet's rays repeat ray 0 and never
// take part.
struct PacketRays {
    __m256 origin[3], inv_dir[3], tmin;
    // The packet's bounds, broadcast: the shared origin, and per axis the least and greatest
    // inverse direction (of one sign), for a test of all eight slots at once (frustum_slots).
    __m256 inv_lo[3], inv_hi[3], tmin_lo;
    RowOffsets rows;  // shared: the rays' direction signs agree
    int kx, ky, kz;
};
static_assert(kRaysPerPacket == 8, "a ray per AVX lane");

// A slot that some of the rays enter: their lanes, and each ray's entry distance.
struct PacketSlot {
    float entry[kRaysPerPacket];
    uint32_t first, count;  // as WideEntry
    int lanes;
};

DR_TARGET_AVX2 inline __m256 load_lanes(const float* x) {
    return _mm256_loadu_ps(x);
}

DR_TARGET_AVX2 inline __m256 widen_lanes(__m256 t) {
    return _mm256_mul_ps(t, _mm256_set1_ps(1.f + 2.f * kGamma3));
}

// slab_test of traverse.h on every lane, against the box with the given near and far planes.
DR_TARGET_AVX2 inline int slab_lanes(const PacketRays& r, const float near[3], const float far[3],
                                     __m256 tmax, __m256& entry) {
    __m256 t0 = r.tmin, t1 = tmax;
    for (int a = 0; a < 3; ++a) {
        const __m256 tn =
            _mm256_mul_ps(_mm256_sub_ps(_mm256_set1_ps(near[a]), r.origin[a]), r.inv_dir[a]);
        const __m256 tf =
            _mm256_mul_ps(_mm256_sub_ps(_mm256_set1_ps(far[a]), r.origin[a]), r.inv_dir[a]);
        t0 = _mm256_max_ps(tn, t0);
        t1 = _mm256_min_ps(tf, t1);
    }
    entry = t0;
    return _mm256_movemask_ps(_mm256_cmp_ps(t0, widen_lanes(t1), _CMP_LE_OQ));
}

// The slots of n that some ray of the packet may enter: a superset of those its rays' own slab
// tests enter, so a slot outside it can be skipped for every ray. The rays share their origin o,
// so (plane - o) is one rounded value per slot; rounded multiplication is monotone in each
// factor, so the entry of every ray lies between (plane - o) times the least and the greatest
// inverse direction, and so does its exit. Entry and exit bound below and above, the test is
// the slab test's, and max, min and widen are monotone: whenever a ray's own test passes, this
// one does. `tmax_hi` is the greatest tmax of the rays in play.
DR_TARGET_AVX2 inline int frustum_slots(const WideNode& n, const PacketRays& r, float tmax_hi) {
    __m256 t0 = r.tmin_lo, t1 = _mm256_set1_ps(tmax_hi);
    for (int a = 0; a < 3; ++a) {
        const __m256 dn = _mm256_sub_ps(_mm256_load_ps(row_at(n, r.rows.near[a], 0)), r.origin[a]);
        const __m256 df = _mm256_sub_ps(_mm256_load_ps(row_at(n, r.rows.far[a], 0)), r.origin[a]);
        const __m256 tn =
            _mm256_min_ps(_mm256_mul_ps(dn, r.inv_lo[a]), _mm256_mul_ps(dn, r.inv_hi[a]));
        const __m256 tf =
            _mm256_max_ps(_mm256_mul_ps(df, r.inv_lo[a]), _mm256_mul_ps(df, r.inv_hi[a]));
        t0 = _mm256_max_ps(tn, t0);
        t1 = _mm256_min_ps(tf, t1);
    }
    return _mm256_movemask_ps(_mm256_cmp_ps(t0, widen_lanes(t1), _CMP_LE_OQ));
}

// The greatest of the lanes' tmax among `lanes`.
inline float greatest_tmax(const float* tmax, int lanes) {
    float t = -std::numeric_limits<float>::infinity();
    for (int m = lanes; m != 0; m &= m - 1) t = std::max(t, tmax[__builtin_ctz(unsigned(m))]);
    return t;
}

// Tests the slots of node n against the rays of `lanes`; returns how many any ray entered, in
// `out`, nearest (by the entry of the lowest ray that entered) first.
DR_TARGET_AVX2 inline int test_node(const WideNode& n, const PacketRays& r, int lanes,
                                    const float* tmax, PacketSlot* out) {
    const __m256 t = load_lanes(tmax);
    const int maybe = frustum_slots(n, r, greatest_tmax(tmax, lanes));
    int k = 0;
    // Slots in use come first; an unused one (first 0, count 0: node 0 is no one's child) has the
    // empty box, which the single-ray walk tests and no ray enters.
    for (int s = 0; s < kWidth && (n.count[s] > 0 || n.first[s] != 0); ++s) {
        if (!(maybe >> s & 1)) continue;
        float near[3], far[3];
        for (int a = 0; a < 3; ++a) {
            near[a] = row_at(n, r.rows.near[a], s)[0];
            far[a] = row_at(n, r.rows.far[a], s)[0];
        }
        __m256 entry;
        const int hit = slab_lanes(r, near, far, t, entry) & lanes;
        if (hit == 0) continue;
        PacketSlot e;
        _mm256_storeu_ps(e.entry, entry);
        e.first = n.first[s];
        e.count = n.count[s];
        e.lanes = hit;
        const float key = e.entry[__builtin_ctz(unsigned(hit))];
        int j = k++;
        for (; j > 0 && out[j - 1].entry[__builtin_ctz(unsigned(out[j - 1].lanes))] > key; --j)
            out[j] = out[j - 1];
        out[j] = e;
    }
    return k;
}

// The packet's walk from the root, which the rays of `lanes` enter: a slot is visited for the rays
// whose own slab tests enter it, nearest first, and popped for those whose best hit so far does
// not lie before its entry, as walk_closest does for one ray. test_leaf(first, count, lanes)
// tests a leaf slot's triangles for those rays and keeps tmax[i] = ray i's best t.
template <class TestLeaf>
DR_TARGET_AVX2 void walk_packet(const MeshTraceTree& tree, const PacketRays& r, int lanes,
                                const float* tmax, TestLeaf& test_leaf, TraceCounters* counters) {
    const auto prefetch_leaf = leaf_prefetcher(tree);
    PacketSlot stack[kWideStack];
    int top = 0;
    PacketSlot cur;
    cur.first = 0;
    cur.count = 0;
    cur.lanes = lanes;
    uint64_t boxes[kRaysPerPacket] = {};
    for (;;) {
        if (cur.count > 0) {
            test_leaf(cur.first, cur.count, cur.lanes);
        } else {
            const WideNode& n = tree.wide.nodes[cur.first];
            PacketSlot entered[kWidth];
            const int used = Avx2Slots::used(n);
            for (int m = cur.lanes; m != 0; m &= m - 1) boxes[__builtin_ctz(unsigned(m))] += used;
            const int k = test_node(n, r, cur.lanes, tmax, entered);
            for (int j = k - 1; j >= 1; --j) {
                prefetch_slot(tree.wide, entered[j].first, entered[j].count, prefetch_leaf);
                stack[top++] = entered[j];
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
            const __m256 ahead =
                _mm256_cmp_ps(load_lanes(cur.entry), widen_lanes(load_lanes(tmax)), _CMP_LE_OQ);
            cur.lanes &= _mm256_movemask_ps(ahead);
        }
        if (cur.lanes == 0) break;
    }
    for (int m = lanes; m != 0; m &= m - 1) {
        const int i = __builtin_ctz(unsigned(m));
        counters[i].box_tests += boxes[i];
    }
}

// The lanes of a packet: each ray's BoxRay constants in lanes, and what the walk needs of them.
struct PacketSetup {
    alignas(32) float lane[7][kRaysPerPacket];  // origin, direction, tmin
    float tmax[kRaysPerPacket];
    int valid;         // the packet's rays
    bool negative[3];  // the rays' shared direction signs (BoxRay::neg)
};

// Loads the rays into lanes (lanes past n repeat ray 0) and makes r's box-test constants; false
// when the rays cannot share a walk: frustum_slots needs one origin, one sign per axis of the
// direction, and inverse directions finite and not zero.
template <class HitT>
DR_TARGET_AVX2 bool set_up_boxes(const Ray* rays, int n, const HitT* best, PacketSetup& p,
                                 PacketRays& r) {
    for (int i = 0; i < kRaysPerPacket; ++i) {
        const Ray& ray = rays[i < n ? i : 0];
        for (int a = 0; a < 3; ++a) {
            if (!(ray.origin[a] == rays[0].origin[a]) || !std::isfinite(ray.origin[a]))
                return false;
            p.lane[a][i] = ray.origin[a];
            p.lane[3 + a][i] = ray.dir[a];
        }
        p.lane[6][i] = ray.tmin;
        p.tmax[i] = best[i < n ? i : 0].t;
    }
    p.valid = (1 << n) - 1;
    const __m256 limit = _mm256_set1_ps(std::numeric_limits<float>::max());
    int neg[3];
    for (int a = 0; a < 3; ++a) {
        r.origin[a] = _mm256_load_ps(p.lane[a]);
        // 1 / d per lane, rounded once as BoxRay's scalar division is.
        r.inv_dir[a] = _mm256_div_ps(_mm256_set1_ps(1.f), _mm256_load_ps(p.lane[3 + a]));
        neg[a] = _mm256_movemask_ps(r.inv_dir[a]);  // std::signbit, as BoxRay::neg
        const __m256 size = _mm256_andnot_ps(_mm256_set1_ps(-0.f), r.inv_dir[a]);
        const int usable =
            _mm256_movemask_ps(_mm256_and_ps(_mm256_cmp_ps(size, limit, _CMP_LE_OQ),
                                             _mm256_cmp_ps(size, _mm256_setzero_ps(), _CMP_GT_OQ)));
        if (neg[a] != 0 && neg[a] != 0xff) return false;
        if (usable != 0xff) return false;
        alignas(32) float inv[kRaysPerPacket];
        _mm256_store_ps(inv, r.inv_dir[a]);
        const auto [lo, hi] = std::minmax_element(inv, inv + kRaysPerPacket);
        r.inv_lo[a] = _mm256_set1_ps(*lo);
        r.inv_hi[a] = _mm256_set1_ps(*hi);
    }
    r.tmin = _mm256_load_ps(p.lane[6]);
    float tmin_lo = p.lane[6][0];
    for (int i = 1; i < kRaysPerPacket; ++i) tmin_lo = std::min(tmin_lo, p.lane[6][i]);
    r.tmin_lo = _mm256_set1_ps(tmin_lo);
    const BoxRay signs(rays[0]);
    r.rows = row_offsets(signs);
    for (int a = 0; a < 3; ++a) p.negative[a] = signs.neg[a];
    return true;
}

// The lanes that enter the tree's root box.
DR_TARGET_AVX2 inline int enter_root_lanes(const MeshTraceTree& tree, const PacketRays& r,
                                           const PacketSetup& p) {
    const Aabb& root = tree.wide.root_box;
    float near[3], far[3];
    for (int a = 0; a < 3; ++a) {
        near[a] = p.negative[a] ? root.max[a] : root.min[a];
        far[a] = p.negative[a] ? root.min[a] : root.max[a];
    }
    __m256 entry;
    return slab_lanes(r, near, far, load_lanes(p.tmax), entry) & p.valid;
}

// closest_hit_packet's walk; false (and nothing traced) when the rays cannot share one.
template <class HitT, class Take>
DR_TARGET_AVX2 bool closest_hit_packet_avx2(const MeshTraceTree& tree, const Ray* rays, int n,
                                            HitT* best, Take& take, TraceCounters* counters) {
    PacketSetup p;
    PacketRays r;
    if (!set_up_boxes(rays, n, best, p, r)) return false;
    const int lanes = enter_root_lanes(tree, r, p);
    if (lanes == 0) {
        for (int i = 0; i < n; ++i) counters[i].box_tests += 1;  // the root box
        return true;
    }
    // The triangle tests' constants, for the rays that enter. They must agree on the axis they
    // are sheared along, by which the leaves' rows are read.
    alignas(ShearedRay) unsigned char sheared_bytes[kRaysPerPacket][sizeof(ShearedRay)];
    alignas(32) unsigned char leaf_bytes[kRaysPerPacket][sizeof(PacketRay<AvxLanes>)];
    auto* sheared = reinterpret_cast<ShearedRay*>(sheared_bytes);
    auto* leaf_rays = reinterpret_cast<PacketRay<AvxLanes>*>(leaf_bytes);
    const int lead = __builtin_ctz(unsigned(lanes));
    for (int m = lanes; m != 0; m &= m - 1) {
        const int i = __builtin_ctz(unsigned(m));
        new (&sheared[i]) ShearedRay(rays[i]);
        if (sheared[i].kx != sheared[lead].kx || sheared[i].ky != sheared[lead].ky) return false;
    }
    for (int m = lanes; m != 0; m &= m - 1) {
        const int i = __builtin_ctz(unsigned(m));
        new (&leaf_rays[i]) PacketRay<AvxLanes>(sheared[i]);
    }
    r.kx = sheared[lead].kx;
    r.ky = sheared[lead].ky;
    r.kz = sheared[lead].kz;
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
                        take(i, q.prim[j], th, best[i]);
                        p.tmax[i] = best[i].t;
                    }
                    return false;
                });
        }
    };
    for (int i = 0; i < n; ++i) counters[i].box_tests += 1;  // the root box
    walk_packet(tree, r, lanes, p.tmax, test_leaf, counters);
    return true;
}
}  // namespace detail

// closest_hit of mesh_bvh.h for rays[0, n), n <= kRaysPerPacket: best[i].t is ray i's tmax on
// entry, and take(i, prim, triangle_hit, best[i]) is offered each hit of ray i within best[i].t.
// The rays walk together when the CPU has AVX2 and they share an origin, the signs of their
// direction and the axis they are sheared along, as a camera's neighbouring pixels do (except
// across the image's centre lines); otherwise one by one. Returns how many walked together (n or
// 0). Adds to counters[i] the boxes and triangles that ray i was tested against.
template <class HitT, class Take>
int closest_hit_packet(const MeshTraceTree& tree, const Ray* rays, int n, HitT* best, Take&& take,
                       TraceCounters* counters) {
    if (n > 1 && n <= kRaysPerPacket && !tree.empty() && trace_isa() == SimdIsa::avx2 &&
        detail::closest_hit_packet_avx2(tree, rays, n, best, take, counters))
        return n;
    for (int i = 0; i < n; ++i)
        closest_hit(
            tree, rays[i], best[i],
            [&](uint32_t prim, const TriangleHit& th, HitT& b) { take(i, prim, th, b); },
            counters[i]);
    return 0;
}

// trace_closest of mesh_bvh.h for rays[0, n), kRaysPerPacket at a time: hits[i] is what
// trace_closest(tree, rays[i]) returns. Returns how many rays walked in packets.
inline int trace_closest_packet(const MeshTraceTree& tree, const Ray* rays, int n, Hit* hits,
                                TraceCounters& counters) {
    int together = 0;
    for (int at = 0; at < n; at += kRaysPerPacket) {
        const int m = std::min(kRaysPerPacket, n - at);
        TraceCounters work[kRaysPerPacket];
        for (int i = 0; i < m; ++i) {
            hits[at + i] = Hit{};
            hits[at + i].t = rays[at + i].tmax;
        }
        together += closest_hit_packet(
            tree, rays + at, m, hits + at,
            [](int, uint32_t p, const TriangleHit& th, Hit& h) {
                if (closer(th.t, p, h)) h = {th.t, p, th.u, th.v};
            },
            work);
        for (int i = 0; i < m; ++i) {
            counters += work[i];
            if (!hits[at + i].found()) hits[at + i].t = std::numeric_limits<float>::infinity();
        }
    }
    return together;
}

}  // namespace dr
