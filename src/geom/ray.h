#pragma once
#include <cmath>
#include <cstdint>
#include <glm/glm.hpp>
#include <limits>

namespace dr {

// A hit is accepted for tmin < t <= tmax.
struct Ray {
    glm::vec3 origin{0};
    glm::vec3 dir{0, 0, 1};
    float tmin = 0.f;
    float tmax = std::numeric_limits<float>::infinity();
};

inline constexpr uint32_t kNoHit = 0xffffffffu;

struct Hit {
    float t = std::numeric_limits<float>::infinity();
    uint32_t prim = kNoHit;
    float u = 0.f, v = 0.f;  // barycentrics of vertices 1 and 2
    bool found() const { return prim != kNoHit; }
};

// Closest-hit order: smaller t wins; equal t goes to the lower primitive id, so the answer never
// depends on the order in which a tree happens to visit triangles.
inline bool closer(float t, uint32_t prim, const Hit& best) {
    return t < best.t || (t == best.t && prim < best.prim);
}

// Work counters for one or many rays (the seed's N_tris, plus box tests).
struct TraceCounters {
    uint64_t box_tests = 0;
    uint64_t tri_tests = 0;
    TraceCounters& operator+=(const TraceCounters& o) {
        box_tests += o.box_tests;
        tri_tests += o.tri_tests;
        return *this;
    }
};

}  // namespace dr
