#pragma once
// Kernel-private: eight floats of AVX, the SseLanes operations at twice the width (the same
// selections: _mm256_max_ps and _mm256_min_ps choose as their SSE forms do).
#include <immintrin.h>

#include "trace/kernel/lanes_sse.h"

namespace dr::kernel {
namespace {

struct AvxLanes : VectorMaskOps {
    using V = __m256;
    using Mask = decltype(V{} < V{});
    static constexpr int kLanes = 8;
    // A whole packet.
    struct Rows {
        const TrianglePacket* p;
        void load(int v, int a, V& out) const { out = _mm256_load_ps(p->p[v][a]); }
    };
    static Rows rows(const TrianglePacket* p, int, uint32_t) { return {p}; }

    static void load(const float* p, V& out) { out = _mm256_load_ps(p); }
    static void store(const V& x, float* p) { _mm256_storeu_ps(p, x); }
    static void splat(float x, V& out) { out = _mm256_set1_ps(x); }
    static void max(const V& a, const V& b, V& out) { out = _mm256_max_ps(a, b); }
    static void min(const V& a, const V& b, V& out) { out = _mm256_min_ps(a, b); }
    static int le_bits(const V& a, const V& b) {
        return _mm256_movemask_ps(_mm256_cmp_ps(a, b, _CMP_LE_OQ));
    }
    static int gt_bits(const V& a, const V& b) {
        return _mm256_movemask_ps(_mm256_cmp_ps(a, b, _CMP_GT_OQ));
    }
    static int bits(const Mask& m) {
        return _mm256_movemask_ps(reinterpret_cast<const __m256&>(m));
    }
    static int count(unsigned b) { return _mm_popcnt_u32(b); }
};

}  // namespace
}  // namespace dr::kernel
