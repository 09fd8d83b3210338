#pragma once
// Kernel-private: traverse.h's slab test on Lanes::kLanes lanes at once, written once for every
// width and every use: eight slots of a wide node against one ray (the planes loaded from the
// node's rows, the ray broadcast), or one box against a packet of rays (the planes broadcast, a
// ray per lane). Lane by lane it makes the scalar test's IEEE operations in the same order, and
// max and min select as its ?: do, so NaN lanes are ignored alike and every decision is the
// scalar one.
#include "bvh/traverse.h"

namespace dr::kernel {
namespace {

// A ray (or a ray per lane) as the slab test's constants in lanes.
template <class Lanes>
struct SlabRay {
    using V = typename Lanes::V;
    V origin[3], inv_dir[3], tmin;
};

// Entry and widened exit distances, per lane, of the boxes with the given near and far planes
// (per axis, chosen by the direction's sign: BoxRay::neg).
template <class Lanes>
[[gnu::always_inline]] inline void slab_lanes(const SlabRay<Lanes>& r,
                                              const typename Lanes::V (&near)[3],
                                              const typename Lanes::V (&far)[3],
                                              const typename Lanes::V& tmax,
                                              typename Lanes::V& entry, typename Lanes::V& exit) {
    using V = typename Lanes::V;
    V t0 = r.tmin, t1 = tmax;
    for (int a = 0; a < 3; ++a) {
        const V tn = (near[a] - r.origin[a]) * r.inv_dir[a];
        const V tf = (far[a] - r.origin[a]) * r.inv_dir[a];
        Lanes::max(tn, t0, t0);
        Lanes::min(tf, t1, t1);
    }
    V widening;
    Lanes::splat(1.f + 2.f * kGamma3, widening);
    entry = t0;
    exit = t1 * widening;  // widen()
}

// The lanes that enter their box: entry <= widened exit.
template <class Lanes>
[[gnu::always_inline]] inline int entered(const typename Lanes::V& entry,
                                          const typename Lanes::V& exit) {
    return Lanes::le_bits(entry, exit);
}

}  // namespace
}  // namespace dr::kernel
