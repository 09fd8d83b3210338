#pragma once
// Where a time across the shutter falls among a mesh's time steps, and a point moved to it: the one
// definition that the trace kernels, the tests' brute force and shading all use, so that every one
// of them puts a moving vertex at the same float position, bit for bit.
#include <glm/glm.hpp>

namespace dr {

// The functions below have internal linkage, as geom/triangle.h's do: the trace kernels compile
// them once per instruction set (trace/kernels.h).

// A time between step `segment` and `segment + 1`, at fraction f in [0, 1] of that segment.
struct StepTime {
    int segment;
    float f;
};

// Time in [0, 1] across the shutter (0: step 0, the shutter's opening; 1: step steps - 1, its
// closing), for steps >= 2. A time outside [0, 1] is clamped, NaN to 0. A time exactly at step k
// < steps - 1 gives (k, 0); time 1 gives (steps - 2, 1). f = x - segment is exact (Sterbenz).
static inline StepTime step_time(float time, int steps) {
    const float t = time > 0.f ? (time < 1.f ? time : 1.f) : 0.f;
    const float x = t * float(steps - 1);
    int segment = int(x);
    if (segment > steps - 2) segment = steps - 2;
    return {segment, x - float(segment)};
}

// a + f * (b - a), each operation rounded on its own (the build has -ffp-contract=off). With f in
// [0, 1] the result lies within 5u max(|a|, |b|) (u = 2^-24) plus an underflow's 2^-149 of the
// exact point on the segment: motion_walk.h widens interpolated boxes by that.
static inline float lerp_step(float a, float b, float f) {
    return a + f * (b - a);
}
static inline glm::vec3 lerp_step(const glm::vec3& a, const glm::vec3& b, float f) {
    return {lerp_step(a.x, b.x, f), lerp_step(a.y, b.y, f), lerp_step(a.z, b.z, f)};
}

}  // namespace dr
