#pragma once
// Traversal with a fixed stack. Closest hit visits the near child first and skips a subtree whose
// entry distance lies beyond the best hit so far (pbrt's Intersect); any hit stops at the first
// hit (pbrt's IntersectP, for shadow rays). Both are generic over what a primitive is, so the
// same code walks a mesh tree and the tree over instances.
#include <cmath>
#include <cstdint>

#include "bvh/bvh.h"
#include "geom/ray.h"
#include "geom/triangle.h"

namespace dr {

// The builder caps tree depth (see build.cpp), so this stack never overflows.
inline constexpr int kTraversalStack = 128;

// Per-ray constants of the slab test.
struct BoxRay {
    glm::vec3 origin, inv_dir;
    bool neg[3];
    float tmin;
    BoxRay() = default;
    explicit BoxRay(const Ray& r) : origin(r.origin), inv_dir(1.f / r.dir), tmin(r.tmin) {
        for (int a = 0; a < 3; ++a) neg[a] = std::signbit(inv_dir[a]);
    }
};

// Slab test. Near and far planes are chosen by the sign of the direction, not by comparing t
// values, so that a ray parallel to an axis with its origin exactly on a face (0 * inf = NaN)
// leaves that axis unconstrained: the comparisons below ignore NaN. The exit distance is widened
// by 2*gamma(3) (pbrt) so that rounding never culls a box the ray actually touches.
inline constexpr float kGamma3 = 3.f * 0x1p-24f / (1.f - 3.f * 0x1p-24f);
inline float widen(float t) {
    return t * (1.f + 2.f * kGamma3);
}

inline bool slab_test(const Node& n, const BoxRay& r, float tmax, float& entry) {
    float t0 = r.tmin, t1 = tmax;
    for (int a = 0; a < 3; ++a) {
        const float lo = r.neg[a] ? n.max[a] : n.min[a];
        const float hi = r.neg[a] ? n.min[a] : n.max[a];
        const float tn = (lo - r.origin[a]) * r.inv_dir[a];
        const float tf = (hi - r.origin[a]) * r.inv_dir[a];
        t0 = tn > t0 ? tn : t0;
        t1 = tf < t1 ? tf : t1;
    }
    entry = t0;
    return t0 <= widen(t1);
}

struct StackEntry {
    uint32_t node;
    float entry;
};

// intersect(prim, best) tests one primitive and updates `best` when it is closer. HitT is any
// type with a float `t`: the best distance so far, which culls subtrees.
template <class HitT, class Intersect>
void closest_hit(const Bvh& bvh, const Ray& ray, HitT& best, Intersect&& intersect,
                 TraceCounters& counters) {
    if (bvh.empty()) return;
    const BoxRay br(ray);
    const Node* nodes = bvh.nodes.data();
    float entry;
    ++counters.box_tests;
    if (!slab_test(nodes[0], br, best.t, entry)) return;
    StackEntry stack[kTraversalStack];
    int top = 0;
    uint32_t current = 0;
    for (;;) {
        const Node& node = nodes[current];
        if (node.is_leaf()) {
            for (uint32_t i = 0; i < node.count; ++i) {
                ++counters.tri_tests;
                intersect(bvh.prims[node.first + i], best);
            }
        } else {
            float e0, e1;
            counters.box_tests += 2;
            const bool h0 = slab_test(nodes[node.first], br, best.t, e0);
            const bool h1 = slab_test(nodes[node.first + 1], br, best.t, e1);
            if (h0 && h1) {
                const bool swap = e1 < e0;
                stack[top++] = {node.first + (swap ? 0u : 1u), swap ? e0 : e1};
                current = node.first + (swap ? 1u : 0u);
                continue;
            }
            if (h0 || h1) {
                current = node.first + (h0 ? 0u : 1u);
                continue;
            }
        }
        // Pop, skipping subtrees that start beyond the best hit. Equal distances are kept: a
        // triangle there may tie with the best hit and win on a lower id.
        for (;;) {
            if (top == 0) return;
            const StackEntry e = stack[--top];
            if (e.entry <= widen(best.t)) {
                current = e.node;
                break;
            }
        }
    }
}

// occluded(prim) returns true when that primitive blocks the ray.
template <class Occluded>
bool any_hit(const Bvh& bvh, const Ray& ray, Occluded&& occluded, TraceCounters& counters) {
    if (bvh.empty()) return false;
    const BoxRay br(ray);
    const Node* nodes = bvh.nodes.data();
    float entry;
    uint32_t stack[kTraversalStack];
    int top = 0;
    stack[top++] = 0;
    while (top > 0) {
        const Node& node = nodes[stack[--top]];
        ++counters.box_tests;
        if (!slab_test(node, br, ray.tmax, entry)) continue;
        if (node.is_leaf()) {
            for (uint32_t i = 0; i < node.count; ++i) {
                ++counters.tri_tests;
                if (occluded(bvh.prims[node.first + i])) return true;
            }
        } else {
            stack[top++] = node.first + 1;
            stack[top++] = node.first;
        }
    }
    return false;
}

}  // namespace dr
