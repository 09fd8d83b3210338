#pragma once
// Triangle boxes in SSE lanes for the refits of the trace trees (mesh_trace_tree.cpp,
// motion_trace_tree.cpp), bit for bit the scalar boxes of geom/aabb.h. SSE2 is baseline x86-64,
// so this needs no kernel translation unit of its own.
#include <immintrin.h>

#include <glm/glm.hpp>
#include <limits>

namespace dr::sse_box {

// A point as (x, y, z, 0), read without touching the bytes past it.
inline __m128 load_point(const glm::vec3& p) {
    const __m128 xy = _mm_loadl_pi(_mm_setzero_ps(), reinterpret_cast<const __m64*>(&p.x));
    return _mm_movelh_ps(xy, _mm_load_ss(&p.z));
}

// The box of triangle_box (aabb.h) and of growing `lo`, `hi` by it, in SSE lanes: glm::min(m, p)
// is `p < m ? p : m`, which is _mm_min_ps(p, m) (and max likewise), so every lane makes the same
// choice, NaN included, and the box is bit for bit the scalar one. A refit is mostly this
// gather, and the scalar box was most of the gather's arithmetic.
inline void grow_by_triangle(__m128 a, __m128 b, __m128 c, __m128& lo, __m128& hi) {
    const __m128 inf = _mm_set1_ps(std::numeric_limits<float>::infinity());
    const __m128 zero = _mm_setzero_ps();
    const __m128 tlo = _mm_min_ps(c, _mm_min_ps(b, _mm_min_ps(a, inf)));
    const __m128 thi = _mm_max_ps(c, _mm_max_ps(b, _mm_max_ps(a, _mm_sub_ps(zero, inf))));
    lo = _mm_min_ps(_mm_add_ps(tlo, zero), lo);  // + 0: Aabb::canonical
    hi = _mm_max_ps(_mm_add_ps(thi, zero), hi);
}

}  // namespace dr::sse_box
