#pragma once
// Four triangles in SSE lanes, for a leaf's triangles to be tested at once. The packet test is a
// filter in front of intersect_triangle, never a second definition of a hit: it forms the edge
// functions of the watertight test with the same float operations in the same order, and drops
// only the lanes where all three are non-zero and of mixed sign. intersect_triangle rejects
// exactly those lanes on its float path, so every hit, tie and miss is decided by the scalar test
// alone, and a tree with packets agrees with brute force bit for bit.
#include <immintrin.h>

#include <cstdint>
#include <glm/glm.hpp>

#include "base/simd_target.h"
#include "geom/triangle.h"

namespace dr {

inline constexpr int kPacketLanes = 4;
// gamma(3) of float arithmetic (Higham): the relative error bound of a sum of three rounded terms.
inline constexpr float kGammaFloat3 = 3.f * 0x1p-24f / (1.f - 3.f * 0x1p-24f);

struct alignas(16) TrianglePacket {
    float p[3][3][kPacketLanes];  // [vertex][axis][lane]
    uint32_t prim[kPacketLanes];  // the triangles' ids; lanes past a leaf's end are unused

    glm::vec3 vertex(int v, int lane) const {
        return {p[v][0][lane], p[v][1][lane], p[v][2][lane]};
    }
    void set(int lane, uint32_t id, const glm::vec3& p0, const glm::vec3& p1, const glm::vec3& p2) {
        const glm::vec3* v[3] = {&p0, &p1, &p2};
        for (int k = 0; k < 3; ++k)
            for (int a = 0; a < 3; ++a) p[k][a][lane] = (*v[k])[a];
        prim[lane] = id;
    }
};

// Packets a leaf of `count` triangles takes.
inline uint32_t packets_for(uint32_t count) {
    return (count + kPacketLanes - 1) / kPacketLanes;
}

// The lane operations of the packet test at two widths, so that the test is written once
// (candidate_lanes): SseLanes tests one packet in SSE lanes, AvxLanes two consecutive packets in
// AVX lanes, the same IEEE operations per lane, so both drop the same lanes. (The pair halves the
// tests of a leaf of 16: W1 frame 19, one thread, side by side, shadow rays 11.6 -> 11.3 ms.)
// AvxLanes' functions are compiled for AVX2 and not forced inline: see base/simd_target.h.
struct SseLanes {
    using V = __m128;
    static constexpr int kPackets = 1;
    // Row [v][axis] of the packets from `p` on.
    static V row(const TrianglePacket* p, int, int v, int a) { return _mm_load_ps(p->p[v][a]); }
    static V splat(float x) { return _mm_set1_ps(x); }
    static V zero() { return _mm_setzero_ps(); }
    static V all_ones() { return _mm_castsi128_ps(_mm_set1_epi32(-1)); }
    static V add(V a, V b) { return _mm_add_ps(a, b); }
    static V sub(V a, V b) { return _mm_sub_ps(a, b); }
    static V mul(V a, V b) { return _mm_mul_ps(a, b); }
    static V and_(V a, V b) { return _mm_and_ps(a, b); }
    static V or_(V a, V b) { return _mm_or_ps(a, b); }
    static V andnot(V a, V b) { return _mm_andnot_ps(a, b); }  // ~a & b
    static V xor_(V a, V b) { return _mm_xor_ps(a, b); }
    static V eq(V a, V b) { return _mm_cmpeq_ps(a, b); }
    static V lt(V a, V b) { return _mm_cmplt_ps(a, b); }
    static int mask(V a) { return _mm_movemask_ps(a); }
};

struct AvxLanes {
    using V = __m256;
    static constexpr int kPackets = 2;
    // `packets` of them left from `p`: a lone last packet fills both halves (its upper lanes are
    // masked off by the caller), so nothing past the leaf is read.
    DR_TARGET_AVX2 static V row(const TrianglePacket* p, int packets, int v, int a) {
        const TrianglePacket* q = packets > 1 ? p + 1 : p;
        return _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_load_ps(p->p[v][a])),
                                    _mm_load_ps(q->p[v][a]), 1);
    }
    DR_TARGET_AVX2 static V splat(float x) { return _mm256_set1_ps(x); }
    DR_TARGET_AVX2 static V zero() { return _mm256_setzero_ps(); }
    DR_TARGET_AVX2 static V all_ones() { return _mm256_castsi256_ps(_mm256_set1_epi32(-1)); }
    DR_TARGET_AVX2 static V add(V a, V b) { return _mm256_add_ps(a, b); }
    DR_TARGET_AVX2 static V sub(V a, V b) { return _mm256_sub_ps(a, b); }
    DR_TARGET_AVX2 static V mul(V a, V b) { return _mm256_mul_ps(a, b); }
    DR_TARGET_AVX2 static V and_(V a, V b) { return _mm256_and_ps(a, b); }
    DR_TARGET_AVX2 static V or_(V a, V b) { return _mm256_or_ps(a, b); }
    DR_TARGET_AVX2 static V andnot(V a, V b) { return _mm256_andnot_ps(a, b); }
    DR_TARGET_AVX2 static V xor_(V a, V b) { return _mm256_xor_ps(a, b); }
    // The ordered, quiet predicates: false for NaN, as _mm_cmpeq_ps and _mm_cmplt_ps are.
    DR_TARGET_AVX2 static V eq(V a, V b) { return _mm256_cmp_ps(a, b, _CMP_EQ_OQ); }
    DR_TARGET_AVX2 static V lt(V a, V b) { return _mm256_cmp_ps(a, b, _CMP_LT_OQ); }
    DR_TARGET_AVX2 static int mask(V a) { return _mm256_movemask_ps(a); }
};

// GCC warns that the AVX instantiations below pass AVX vectors in baseline code. They are always
// inlined into AVX2 code (the walk), so no such call is ever made.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"

// ShearedRay broadcast to the lanes.
template <class Lanes>
struct PacketRay {
    using V = typename Lanes::V;
    V origin[3];  // indexed by ShearedRay's kx, ky, kz
    V sx, sy, sz;
    // All ones when tmin >= 0, so that a hit behind the origin is a miss (see candidate_lanes).
    V behind_is_miss;
    int kx, ky, kz;
    [[gnu::always_inline]] explicit PacketRay(const ShearedRay& r) : kx(r.kx), ky(r.ky), kz(r.kz) {
        for (int a = 0; a < 3; ++a) origin[a] = Lanes::splat(r.origin[a]);
        sx = Lanes::splat(r.sx);
        sy = Lanes::splat(r.sy);
        sz = Lanes::splat(r.sz);
        behind_is_miss = r.tmin >= 0.f ? Lanes::all_ones() : Lanes::zero();
    }
};

// Which lanes a packet test drops (candidate_lanes). Behind the origin pays for shadow rays, which
// start on a surface; rays from a camera seldom meet triangles behind them, and skipping that
// test made primary rays about 3% faster (W1 frame 19, one thread, side by side).
enum class PacketFilter { line, line_and_behind };

// The lanes among `valid` (a bit per lane) of the Lanes::kPackets packets from `p` (of which
// `packets` are left in the leaf) that intersect_triangle might hit. Two kinds of lane are
// dropped, both ones the scalar test rejects on its float path (the second only with
// PacketFilter::line_and_behind):
// - all three edge functions non-zero and of mixed sign: the ray's line misses the triangle;
// - all three non-zero and of one sign, and the distance provably behind the origin (when tmin
//   >= 0): a shadow ray meets its own triangle, and the far side of the mesh, there. The scalar
//   test forms the distance's numerator u*az + v*bz + w*cz in double from these same float
//   values; in float it is within gamma(3) S of it, S the sum of the terms' magnitudes (plus an
//   absolute 2^-120 for underflow), so a float numerator beyond 4 gamma(3) S against the sign
//   of the determinant u + v + w has the double's sign too, and t < 0. Infinities and NaNs fail
//   the comparison and go to the scalar test.
// Always inlined: as a call it cost the walk its vector registers (all caller-saved) on every
// packet; W1 frame 19, one thread, side by side: shadow rays 11.9 -> 11.5 ms.
template <PacketFilter Filter, class Lanes>
[[gnu::always_inline]] inline int candidate_lanes(const TrianglePacket* p, int packets,
                                                  const PacketRay<Lanes>& r, int valid) {
    using L = Lanes;
    using V = typename L::V;
    V ex[3], ey[3], ez[3];  // a, b, c of intersect_triangle, sheared
    for (int v = 0; v < 3; ++v) {
        const V dx = L::sub(L::row(p, packets, v, r.kx), r.origin[r.kx]);
        const V dy = L::sub(L::row(p, packets, v, r.ky), r.origin[r.ky]);
        const V dz = L::sub(L::row(p, packets, v, r.kz), r.origin[r.kz]);
        ex[v] = L::sub(dx, L::mul(r.sx, dz));
        ey[v] = L::sub(dy, L::mul(r.sy, dz));
        ez[v] = L::mul(r.sz, dz);
    }
    const V u = L::sub(L::mul(ex[2], ey[1]), L::mul(ey[2], ex[1]));
    const V v = L::sub(L::mul(ex[0], ey[2]), L::mul(ey[0], ex[2]));
    const V w = L::sub(L::mul(ex[1], ey[0]), L::mul(ey[1], ex[0]));
    const V zero = L::zero();
    const V any_zero = L::or_(L::or_(L::eq(u, zero), L::eq(v, zero)), L::eq(w, zero));
    const V any_neg = L::or_(L::or_(L::lt(u, zero), L::lt(v, zero)), L::lt(w, zero));
    const V any_pos = L::or_(L::or_(L::lt(zero, u), L::lt(zero, v)), L::lt(zero, w));
    const V mixed = L::and_(any_neg, any_pos);
    if constexpr (Filter == PacketFilter::line) return valid & ~L::mask(L::andnot(any_zero, mixed));
    // Behind the origin: the numerator's sign, taken against u's (the determinant's, since u, v
    // and w share it here), is negative beyond the error bound.
    const V sign_bit = L::splat(-0.f);
    const V tu = L::mul(u, ez[0]), tv = L::mul(v, ez[1]), tw = L::mul(w, ez[2]);
    const V num = L::add(L::add(tu, tv), tw);
    const V mag =
        L::add(L::add(L::andnot(sign_bit, tu), L::andnot(sign_bit, tv)), L::andnot(sign_bit, tw));
    const V bound = L::add(L::mul(mag, L::splat(4.f * kGammaFloat3)), L::splat(0x1p-120f));
    const V against = L::xor_(num, L::and_(sign_bit, u));  // num * sign(u)
    const V behind =
        L::and_(r.behind_is_miss, L::andnot(mixed, L::lt(against, L::sub(zero, bound))));
    const int dropped = L::mask(L::andnot(any_zero, L::or_(mixed, behind)));
    return valid & ~dropped;
}

#pragma GCC diagnostic pop

// intersect_triangle on one lane of a packet.
inline bool intersect_lane(const ShearedRay& r, const TrianglePacket& p, int lane, float tmax,
                           TriangleHit& out) {
    return intersect_triangle(r, p.vertex(0, lane), p.vertex(1, lane), p.vertex(2, lane), tmax,
                              out);
}

}  // namespace dr
