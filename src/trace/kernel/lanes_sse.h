#pragma once
// Kernel-private (included only by the kernel translation units and their probes): the lanes the
// generic kernels compute in, four floats of SSE. Every Lanes type offers the same operations,
// each the same IEEE operation per lane, so a kernel written once over Lanes makes the same
// decisions at every width. Arithmetic is GCC's vector operators, which compile to the
// translation unit's instruction set; loads, selections, comparisons and sign bits are the
// Lanes' own.
#include <immintrin.h>

#include <cstdint>

#include "trace/triangle_packet.h"

namespace dr::kernel {
namespace {

// Comparisons and sign operations by GCC's vector operators, for the widths whose comparisons
// give lane masks (SSE, AVX).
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
    // Where a step of the packet test reads its rows: packet p from lane `lane` on (`left` lanes
    // of the leaf from there), half a packet.
    struct Rows {
        const TrianglePacket* p;
        int lane;
        void load(int v, int a, V& out) const { out = _mm_load_ps(p->p[v][a] + lane); }
    };
    static Rows rows(const TrianglePacket* p, int lane, uint32_t) { return {p, lane}; }

    static void load(const float* p, V& out) { out = _mm_load_ps(p); }
    static void store(const V& x, float* p) { _mm_storeu_ps(p, x); }
    static void splat(float x, V& out) { out = _mm_set1_ps(x); }
    // `a > b ? a : b` and `a < b ? a : b` per lane, as the scalar code selects (NaN: b).
    static void max(const V& a, const V& b, V& out) { out = _mm_max_ps(a, b); }
    static void min(const V& a, const V& b, V& out) { out = _mm_min_ps(a, b); }
    // A bit per lane of a <= b and a > b (ordered).
    static int le_bits(const V& a, const V& b) { return _mm_movemask_ps(_mm_cmple_ps(a, b)); }
    static int gt_bits(const V& a, const V& b) { return _mm_movemask_ps(_mm_cmpgt_ps(a, b)); }
    static int bits(const Mask& m) { return _mm_movemask_ps(reinterpret_cast<const __m128&>(m)); }
    // Set bits, spelled out: the baseline instruction set has no popcnt, and the library call it
    // would otherwise be costs a call per node.
    static int count(unsigned b) {
        b = b - ((b >> 1) & 0x55u);
        b = (b & 0x33u) + ((b >> 2) & 0x33u);
        return int((b + (b >> 4)) & 0x0fu);
    }
};

}  // namespace
}  // namespace dr::kernel
