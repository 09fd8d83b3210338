#pragma once
// Kernel-private: sixteen floats of AVX-512, comparing into mask registers. GCC lowers a
// comparison of 512-bit vectors written with operators lane by lane (a scalar compare each), so
// these lanes make their comparisons and sign operations themselves.
#include <immintrin.h>

#include "trace/kernel/lanes_avx.h"

namespace dr::kernel {
namespace {

struct Avx512Lanes {
    using V = __m512;
    using Mask = int;  // a bit per lane
    static constexpr int kLanes = 16;
    // Two packets: lanes 8-15 are the next packet's, so a step starts on a packet. A step with
    // eight lanes or fewer left reads its packet twice rather than the packet after it, whose
    // lines nothing has asked for.
    struct Rows {
        const TrianglePacket *low, *high;
        void load(int v, int a, V& out) const {
            out = _mm512_insertf32x8(_mm512_castps256_ps512(_mm256_load_ps(low->p[v][a])),
                                     _mm256_load_ps(high->p[v][a]), 1);
        }
    };
    static Rows rows(const TrianglePacket* p, int, uint32_t left) {
        return {p, p + (left > uint32_t(kPacketLanes))};
    }

    static void load(const float* p, V& out) { out = _mm512_load_ps(p); }
    static void splat(float x, V& out) { out = _mm512_set1_ps(x); }
    static void signs(const V& u, const V& v, const V& w, Mask& any_zero, Mask& any_neg,
                      Mask& any_pos) {
        const V zero = _mm512_setzero_ps();
        any_zero = _mm512_cmp_ps_mask(u, zero, _CMP_EQ_OQ) |
                   _mm512_cmp_ps_mask(v, zero, _CMP_EQ_OQ) |
                   _mm512_cmp_ps_mask(w, zero, _CMP_EQ_OQ);
        any_neg = _mm512_cmp_ps_mask(u, zero, _CMP_LT_OQ) |
                  _mm512_cmp_ps_mask(v, zero, _CMP_LT_OQ) | _mm512_cmp_ps_mask(w, zero, _CMP_LT_OQ);
        any_pos = _mm512_cmp_ps_mask(zero, u, _CMP_LT_OQ) |
                  _mm512_cmp_ps_mask(zero, v, _CMP_LT_OQ) | _mm512_cmp_ps_mask(zero, w, _CMP_LT_OQ);
    }
    static void less(const V& a, const V& b, Mask& out) {
        out = _mm512_cmp_ps_mask(a, b, _CMP_LT_OQ);
    }
    static void magnitude(const V& x, V& out) {
        out = _mm512_castsi512_ps(
            _mm512_and_si512(_mm512_castps_si512(x), _mm512_set1_epi32(0x7fffffff)));
    }
    static void times_sign_of(const V& x, const V& s, V& out) {
        const __m512i sign =
            _mm512_and_si512(_mm512_castps_si512(s), _mm512_set1_epi32(int(0x80000000u)));
        out = _mm512_castsi512_ps(_mm512_xor_si512(_mm512_castps_si512(x), sign));
    }
    static int bits(Mask m) { return m; }
    static int count(unsigned b) { return _mm_popcnt_u32(b); }
};

}  // namespace
}  // namespace dr::kernel
