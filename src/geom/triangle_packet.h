#pragma once
// Eight triangles as rows of lanes, for a leaf's triangles to be tested at once. The packet test is
// a filter in front of intersect_triangle, never a second definition of a hit: it forms the edge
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

inline constexpr int kPacketLanes = 8;
// gamma(3) of float arithmetic (Higham): the relative error bound of a sum of three rounded terms.
inline constexpr float kGammaFloat3 = 3.f * 0x1p-24f / (1.f - 3.f * 0x1p-24f);

struct alignas(32) TrianglePacket {
    float p[3][3][kPacketLanes];  // [vertex][axis][lane]
    uint32_t prim[kPacketLanes];  // the triangles' ids; lanes past a leaf's end are unused

    glm::vec3 vertex(int v, int lane) const {
        return {p[v][0][lane], p[v][1][lane], p[v][2][lane]};
    }
    // cross(p1 - p0, p2 - p0) of the lane's triangle, unnormalised: from the mesh's vertices
    // gathered here, so bit for bit what the mesh itself gives.
    glm::vec3 geometric_normal(int lane) const {
        const glm::vec3 p0 = vertex(0, lane);
        return glm::cross(vertex(1, lane) - p0, vertex(2, lane) - p0);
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

// The packet test at three widths, written once (candidate_lanes): SseLanes tests half a packet
// in SSE lanes, AvxLanes a whole one in AVX lanes, Avx512Lanes two in AVX-512 lanes. Lane by lane
// all make the same IEEE operations (no FMA: see base/simd_target.h), so they drop the same lanes.
// (Eight lanes to a packet rather than four: a row is one AVX load, not two halves put together.
// Benchmark, one thread, two alternating pairs of runs: twist's shadow rays 1.06 -> 1.11-1.15 of
// Embree, explode's primary rays on the refit tree 1.17 -> 1.25, W1 within noise; 8 more bytes
// per triangle.) The arithmetic is operators, which compile to whatever the function they end
// up in is compiled for. Loads, comparisons and sign bits are the Lanes' own: GCC lowers a
// comparison of 512-bit vectors in baseline code lane by lane (scalar compares, 3x slower
// traversal), even once it is inlined into AVX-512 code, so Avx512Lanes compares into mask
// registers itself. No Lanes function takes or returns a vector by value: clang refuses such calls
// from baseline code, and the kernel is baseline code until it is inlined into a walk.
struct VectorMaskOps {
    // Per lane: whether any of u, v, w is zero, negative or positive (ordered comparisons).
    template <class V, class Mask>
    [[gnu::always_inline]] static void signs(const V& u, const V& v, const V& w, Mask& any_zero,
                                             Mask& any_neg, Mask& any_pos) {
        const V zero{};
        any_zero = (u == zero) | (v == zero) | (w == zero);
        any_neg = (u < zero) | (v < zero) | (w < zero);
        any_pos = (zero < u) | (zero < v) | (zero < w);
    }
    template <class V, class Mask>
    [[gnu::always_inline]] static void less(const V& a, const V& b, Mask& out) {
        out = a < b;
    }
    // |x| and x * sign(s), by their sign bits (exact).
    template <class V>
    [[gnu::always_inline]] static void magnitude(const V& x, V& out) {
        using Mask = decltype(x < x);
        out = V(Mask(x) & (Mask{} + 0x7fffffff));
    }
    template <class V>
    [[gnu::always_inline]] static void times_sign_of(const V& x, const V& s, V& out) {
        using Mask = decltype(x < x);
        out = V(Mask(x) ^ (Mask(s) & (Mask{} + int(0x80000000u))));
    }
};

struct SseLanes : VectorMaskOps {
    using V = __m128;
    using Mask = decltype(V{} < V{});  // a lane mask: all bits set or clear
    static constexpr int kLanes = 4;
    // Where a step's rows lie: packet p from lane `lane` on (`left` lanes of the leaf from there).
    struct Rows {
        const TrianglePacket* p;
        int lane;
        // Row [v][axis].
        void load(int v, int a, V& out) const { out = _mm_load_ps(p->p[v][a] + lane); }
    };
    static Rows rows(const TrianglePacket* p, int lane, uint32_t) { return {p, lane}; }
    static void splat(float x, V& out) { out = _mm_set1_ps(x); }
    static int bits(const Mask& m) { return _mm_movemask_ps(reinterpret_cast<const __m128&>(m)); }
};

struct AvxLanes : VectorMaskOps {
    using V = __m256;
    using Mask = decltype(V{} < V{});
    static constexpr int kLanes = 8;
    struct Rows {
        const TrianglePacket* p;
        DR_TARGET_AVX2 void load(int v, int a, V& out) const { out = _mm256_load_ps(p->p[v][a]); }
    };
    static Rows rows(const TrianglePacket* p, int, uint32_t) { return {p}; }
    DR_TARGET_AVX2 static void splat(float x, V& out) { out = _mm256_set1_ps(x); }
    DR_TARGET_AVX2 static int bits(const Mask& m) {
        return _mm256_movemask_ps(reinterpret_cast<const __m256&>(m));
    }
};

// Two packets at once: lanes 8-15 are the next packet's, so a step starts on a packet. A step with
// eight lanes or fewer left reads its packet twice rather than the packet after it, whose lines
// nothing has asked for.
struct Avx512Lanes {
    using V = __m512;
    using Mask = int;  // a bit per lane
    static constexpr int kLanes = 16;
    struct Rows {
        const TrianglePacket *low, *high;
        DR_TARGET_AVX512 void load(int v, int a, V& out) const {
            out = _mm512_insertf32x8(_mm512_castps256_ps512(_mm256_load_ps(low->p[v][a])),
                                     _mm256_load_ps(high->p[v][a]), 1);
        }
    };
    static Rows rows(const TrianglePacket* p, int, uint32_t left) {
        return {p, p + (left > uint32_t(kPacketLanes))};
    }
    DR_TARGET_AVX512 static void splat(float x, V& out) { out = _mm512_set1_ps(x); }
    DR_TARGET_AVX512 static void signs(const V& u, const V& v, const V& w, Mask& any_zero,
                                       Mask& any_neg, Mask& any_pos) {
        const V zero = _mm512_setzero_ps();
        any_zero = _mm512_cmp_ps_mask(u, zero, _CMP_EQ_OQ) |
                   _mm512_cmp_ps_mask(v, zero, _CMP_EQ_OQ) |
                   _mm512_cmp_ps_mask(w, zero, _CMP_EQ_OQ);
        any_neg = _mm512_cmp_ps_mask(u, zero, _CMP_LT_OQ) |
                  _mm512_cmp_ps_mask(v, zero, _CMP_LT_OQ) | _mm512_cmp_ps_mask(w, zero, _CMP_LT_OQ);
        any_pos = _mm512_cmp_ps_mask(zero, u, _CMP_LT_OQ) |
                  _mm512_cmp_ps_mask(zero, v, _CMP_LT_OQ) | _mm512_cmp_ps_mask(zero, w, _CMP_LT_OQ);
    }
    DR_TARGET_AVX512 static void less(const V& a, const V& b, Mask& out) {
        out = _mm512_cmp_ps_mask(a, b, _CMP_LT_OQ);
    }
    DR_TARGET_AVX512 static void magnitude(const V& x, V& out) {
        out = _mm512_castsi512_ps(
            _mm512_and_si512(_mm512_castps_si512(x), _mm512_set1_epi32(0x7fffffff)));
    }
    DR_TARGET_AVX512 static void times_sign_of(const V& x, const V& s, V& out) {
        const __m512i sign =
            _mm512_and_si512(_mm512_castps_si512(s), _mm512_set1_epi32(int(0x80000000u)));
        out = _mm512_castsi512_ps(_mm512_xor_si512(_mm512_castps_si512(x), sign));
    }
    static int bits(Mask m) { return m; }
};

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
// start on a surface; rays from a camera seldom meet triangles behind them, and skipping that
// test made primary rays about 3% faster (W1 frame 19, one thread, side by side).
enum class PacketFilter { line, line_and_behind };

// The lanes among `valid` (a bit per lane) of packet `p`, Lanes::kLanes of them from lane
// `lane` on, that intersect_triangle might hit. Two kinds of lane are dropped, both ones the scalar
// test rejects on its float path (the second only with PacketFilter::line_and_behind):
// - all three edge functions non-zero and of mixed sign: the ray's line misses the triangle;
// - all three non-zero and of one sign, and the distance provably behind the origin (when tmin
//   >= 0): a shadow ray meets its own triangle, and the far side of the mesh, there. The scalar
//   test forms the distance's numerator u*az + v*bz + w*cz in double from these same float
//   values; in float it is within gamma(3) S of it, S the sum of the terms' magnitudes (plus an
//   absolute 2^-120 for underflow), so a float numerator beyond 4 gamma(3) S against the sign
//   of the determinant u + v + w has the double's sign too, and t < 0. Infinities and NaNs fail
//   the comparison and go to the scalar test.
// Comparisons are the ordered ones (false for NaN), as _mm_cmplt_ps is. Always inlined: as a
// call it cost the walk its vector registers (all caller-saved) on every packet; W1 frame 19,
// one thread, side by side: shadow rays 11.9 -> 11.5 ms.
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

}  // namespace dr
