#pragma once
// Kernel-private: the packet test, a filter in front of intersect_triangle, never a second
// definition of a hit. It forms the edge functions of the watertight test with the same float
// operations in the same order, and drops only lanes that intersect_triangle rejects on its float
// path, so every hit, tie and miss is decided by the scalar test alone, and a tree with packets
// agrees with brute force bit for bit. Written once over Lanes (lanes_*.h): SseLanes tests half
// a packet, AvxLanes a whole one, Avx512Lanes two.
#include <cstdint>

#include "geom/triangle.h"
#include "trace/hit.h"
#include "trace/mesh_trace_tree.h"
#include "trace/triangle_packet.h"

namespace dr::kernel {
namespace {

// gamma(3) of float arithmetic (Higham): the relative error bound of a sum of three rounded terms.
inline constexpr float kGammaFloat3 = 3.f * 0x1p-24f / (1.f - 3.f * 0x1p-24f);

// ShearedRay broadcast to the lanes.
template <class Lanes>
struct PacketRay {
    using V = typename Lanes::V;
    V origin[3];  // indexed by ShearedRay's kx, ky, kz
    V sx, sy, sz;
    // Lanes all set when tmin >= 0, so that a hit behind the origin is a miss (candidate_lanes).
    bool behind_is_miss;
    int kx, ky, kz;
    [[gnu::always_inline]] explicit PacketRay(const ShearedRay& r)
        : behind_is_miss(r.tmin >= 0.f), kx(r.kx), ky(r.ky), kz(r.kz) {
        for (int a = 0; a < 3; ++a) Lanes::splat(r.origin[a], origin[a]);
        Lanes::splat(r.sx, sx);
        Lanes::splat(r.sy, sy);
        Lanes::splat(r.sz, sz);
    }
};

// Which lanes a packet test drops (candidate_lanes). Behind the origin pays for shadow rays, which
// start on a surface; rays from a camera seldom meet triangles behind them.
enum class PacketFilter { line, line_and_behind };

// The lanes among `valid` (a bit per lane) of `rows` that intersect_triangle might hit. Two kinds
// of lane are dropped, both ones the scalar test rejects on its float path (the second only with
// PacketFilter::line_and_behind):
// - all three edge functions non-zero and of mixed sign: the ray's line misses the triangle;
// - all three non-zero and of one sign, and the distance provably behind the origin (when tmin
//   >= 0): a shadow ray meets its own triangle, and the far side of the mesh, there. The scalar
//   test forms the distance's numerator u*az + v*bz + w*cz in double from these same float
//   values; in float it is within gamma(3) S of it, S the sum of the terms' magnitudes (plus an
//   absolute 2^-120 for underflow), so a float numerator beyond 4 gamma(3) S against the sign
//   of the determinant u + v + w has the double's sign too, and t < 0. Infinities and NaNs fail
//   the comparison and go to the scalar test.
// Comparisons are the ordered ones (false for NaN). Always inlined: as a call it would cost the
// walk its vector registers (all caller-saved) on every packet.
template <PacketFilter Filter, class Lanes>
[[gnu::always_inline]] inline int candidate_lanes(const typename Lanes::Rows& rows,
                                                  const PacketRay<Lanes>& r, int valid) {
    using V = typename Lanes::V;
    using M = typename Lanes::Mask;
    V ex[3], ey[3], ez[3];  // a, b, c of intersect_triangle, sheared
    for (int v = 0; v < 3; ++v) {
        V x, y, z;
        rows.load(v, r.kx, x);
        rows.load(v, r.ky, y);
        rows.load(v, r.kz, z);
        const V dx = x - r.origin[r.kx], dy = y - r.origin[r.ky], dz = z - r.origin[r.kz];
        ex[v] = dx - r.sx * dz;
        ey[v] = dy - r.sy * dz;
        ez[v] = r.sz * dz;
    }
    const V u = ex[2] * ey[1] - ey[2] * ex[1];
    const V v = ex[0] * ey[2] - ey[0] * ex[2];
    const V w = ex[1] * ey[0] - ey[1] * ex[0];
    M any_zero, any_neg, any_pos;
    Lanes::signs(u, v, w, any_zero, any_neg, any_pos);
    const M mixed = any_neg & any_pos;
    if (Filter == PacketFilter::line || !r.behind_is_miss)
        return valid & ~Lanes::bits(mixed & ~any_zero);
    // Behind the origin: the numerator's sign, taken against u's (the determinant's, since u, v
    // and w share it here), is negative beyond the error bound.
    const V tu = u * ez[0], tv = v * ez[1], tw = w * ez[2];
    const V num = tu + tv + tw;
    V mu, mv, mw, against;
    Lanes::magnitude(tu, mu);
    Lanes::magnitude(tv, mv);
    Lanes::magnitude(tw, mw);
    const V bound = (mu + mv + mw) * (4.f * kGammaFloat3) + 0x1p-120f;
    Lanes::times_sign_of(num, u, against);
    M beyond;
    Lanes::less(against, V{} - bound, beyond);
    const M behind = ~mixed & beyond;
    return valid & ~Lanes::bits((mixed | behind) & ~any_zero);
}

// intersect_triangle on one lane of a packet.
inline bool intersect_lane(const ShearedRay& r, const TrianglePacket& p, int lane, float tmax,
                           TriangleHit& out) {
    return intersect_triangle(r, p.vertex(0, lane), p.vertex(1, lane), p.vertex(2, lane), tmax,
                              out);
}

// Keeps a triangle hit of instance `inst` in `h` if it is closer, and where it lies in `at`.
[[gnu::always_inline]] inline void take_closer(uint32_t inst, const TrianglePacket& q, int lane,
                                               const TriangleHit& th, SceneHit& h, HitLane& at) {
    const uint32_t p = q.prim[lane];
    if (!closer(th.t, inst, p, h)) return;
    h = {th.t, inst, p, th.u, th.v};
    at = {&q, lane};
}

// The lanes in use of a leaf of `count` triangles from its lane k on, up to `lanes`.
inline int valid_lanes(uint32_t k, uint32_t count, int lanes) {
    const uint32_t left = count - k;
    return left >= uint32_t(lanes) ? (1 << lanes) - 1 : (1 << left) - 1;
}

// on_lane(packet, lane) for every lane of the leaf's packets that may be hit, in leaf order;
// stops when it returns true. Returns whether it did. The triangles are tested Lanes::kLanes at
// a time.
template <PacketFilter Filter, class Lanes, class OnLane>
[[gnu::always_inline]] inline bool for_candidates(const MeshTraceTree& tree,
                                                  const PacketRay<Lanes>& pr, uint32_t first,
                                                  uint32_t count, OnLane&& on_lane) {
    constexpr int step = Lanes::kLanes;
    for (uint32_t k = 0; k < count; k += step) {
        const TrianglePacket* p = &tree.packets[first + k / kPacketLanes];
        const int from = int(k % kPacketLanes);
        const int valid = valid_lanes(k, count, step);
        const auto rows = Lanes::rows(p, from, count - k);
        for (int m = candidate_lanes<Filter, Lanes>(rows, pr, valid); m != 0; m &= m - 1) {
            const int lane = from + __builtin_ctz(unsigned(m));  // past 7 in the next packet
            if (on_lane(p[lane / kPacketLanes], lane % kPacketLanes)) return true;
        }
    }
    return false;
}

}  // namespace
}  // namespace dr::kernel
