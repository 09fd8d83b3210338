#pragma once
// Four triangles in SSE lanes, for a leaf's triangles to be tested at once. The packet test is a
// filter in front of intersect_triangle, never a second definition of a hit: it forms the edge
// functions of the watertight test with the same float operations in the same order, and drops
// only the lanes where all three are non-zero and of mixed sign. intersect_triangle rejects
// exactly those lanes on its float path, so every hit, tie and miss is decided by the scalar test
// alone, and a tree with packets agrees with brute force bit for bit.
#include <xmmintrin.h>

#include <cstdint>
#include <glm/glm.hpp>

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

// ShearedRay broadcast to the lanes.
struct PacketRay {
    __m128 origin[3];  // indexed by ShearedRay's kx, ky, kz
    __m128 sx, sy, sz;
    // All ones when tmin >= 0, so that a hit behind the origin is a miss (see candidate_lanes).
    __m128 behind_is_miss;
    int kx, ky, kz;
    explicit PacketRay(const ShearedRay& r) : kx(r.kx), ky(r.ky), kz(r.kz) {
        for (int a = 0; a < 3; ++a) origin[a] = _mm_set1_ps(r.origin[a]);
        sx = _mm_set1_ps(r.sx);
        sy = _mm_set1_ps(r.sy);
        sz = _mm_set1_ps(r.sz);
        behind_is_miss = r.tmin >= 0.f ? _mm_castsi128_ps(_mm_set1_epi32(-1)) : _mm_setzero_ps();
    }
};

// Which lanes a packet test drops (candidate_lanes). Behind the origin pays for shadow rays, which
// start on a surface; rays from a camera seldom meet triangles behind them, and skipping that
// test made primary rays about 3% faster (W1 frame 19, one thread, side by side).
enum class PacketFilter { line, line_and_behind };

// The lanes of `p` among `valid` (a bit per lane) that intersect_triangle might hit. Two kinds of
// lane are dropped, both ones the scalar test rejects on its float path (the second only with
// PacketFilter::line_and_behind):
// - all three edge functions non-zero and of mixed sign: the ray's line misses the triangle;
// - all three non-zero and of one sign, and the distance provably behind the origin (when tmin
//   >= 0): a shadow ray meets its own triangle, and the far side of the mesh, there. The scalar
//   test forms the distance's numerator u*az + v*bz + w*cz in double from these same float
//   values; in float it is within gamma(3) S of it, S the sum of the terms' magnitudes (plus an
//   absolute 2^-120 for underflow), so a float numerator beyond 4 gamma(3) S against the sign
//   of the determinant u + v + w has the double's sign too, and t < 0. Infinities and NaNs fail
//   the comparison and go to the scalar test.
template <PacketFilter Filter>
int candidate_lanes(const TrianglePacket& p, const PacketRay& r, int valid) {
    __m128 ex[3], ey[3], ez[3];  // a, b, c of intersect_triangle, sheared
    for (int v = 0; v < 3; ++v) {
        const __m128 dx = _mm_sub_ps(_mm_load_ps(p.p[v][r.kx]), r.origin[r.kx]);
        const __m128 dy = _mm_sub_ps(_mm_load_ps(p.p[v][r.ky]), r.origin[r.ky]);
        const __m128 dz = _mm_sub_ps(_mm_load_ps(p.p[v][r.kz]), r.origin[r.kz]);
        ex[v] = _mm_sub_ps(dx, _mm_mul_ps(r.sx, dz));
        ey[v] = _mm_sub_ps(dy, _mm_mul_ps(r.sy, dz));
        ez[v] = _mm_mul_ps(r.sz, dz);
    }
    const __m128 u = _mm_sub_ps(_mm_mul_ps(ex[2], ey[1]), _mm_mul_ps(ey[2], ex[1]));
    const __m128 v = _mm_sub_ps(_mm_mul_ps(ex[0], ey[2]), _mm_mul_ps(ey[0], ex[2]));
    const __m128 w = _mm_sub_ps(_mm_mul_ps(ex[1], ey[0]), _mm_mul_ps(ey[1], ex[0]));
    const __m128 zero = _mm_setzero_ps();
    const __m128 any_zero =
        _mm_or_ps(_mm_or_ps(_mm_cmpeq_ps(u, zero), _mm_cmpeq_ps(v, zero)), _mm_cmpeq_ps(w, zero));
    const __m128 any_neg =
        _mm_or_ps(_mm_or_ps(_mm_cmplt_ps(u, zero), _mm_cmplt_ps(v, zero)), _mm_cmplt_ps(w, zero));
    const __m128 any_pos =
        _mm_or_ps(_mm_or_ps(_mm_cmpgt_ps(u, zero), _mm_cmpgt_ps(v, zero)), _mm_cmpgt_ps(w, zero));
    const __m128 mixed = _mm_and_ps(any_neg, any_pos);
    if constexpr (Filter == PacketFilter::line)
        return valid & ~_mm_movemask_ps(_mm_andnot_ps(any_zero, mixed));
    // Behind the origin: the numerator's sign, taken against u's (the determinant's, since u, v
    // and w share it here), is negative beyond the error bound.
    const __m128 abs_mask = _mm_castsi128_ps(_mm_set1_epi32(0x7fffffff));
    const __m128 tu = _mm_mul_ps(u, ez[0]), tv = _mm_mul_ps(v, ez[1]), tw = _mm_mul_ps(w, ez[2]);
    const __m128 num = _mm_add_ps(_mm_add_ps(tu, tv), tw);
    const __m128 mag = _mm_add_ps(_mm_add_ps(_mm_and_ps(tu, abs_mask), _mm_and_ps(tv, abs_mask)),
                                  _mm_and_ps(tw, abs_mask));
    const __m128 bound =
        _mm_add_ps(_mm_mul_ps(mag, _mm_set1_ps(4.f * kGammaFloat3)), _mm_set1_ps(0x1p-120f));
    const __m128 against = _mm_xor_ps(num, _mm_andnot_ps(abs_mask, u));  // num * sign(u)
    const __m128 behind = _mm_and_ps(
        r.behind_is_miss, _mm_andnot_ps(mixed, _mm_cmplt_ps(against, _mm_sub_ps(zero, bound))));
    const int dropped = _mm_movemask_ps(_mm_andnot_ps(any_zero, _mm_or_ps(mixed, behind)));
    return valid & ~dropped;
}

// intersect_triangle on one lane of a packet.
inline bool intersect_lane(const ShearedRay& r, const TrianglePacket& p, int lane, float tmax,
                           TriangleHit& out) {
    return intersect_triangle(r, p.vertex(0, lane), p.vertex(1, lane), p.vertex(2, lane), tmax,
                              out);
}

}  // namespace dr
