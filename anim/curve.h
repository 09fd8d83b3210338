#pragma once
// Keyed curves over time in seconds: pure functions of t, for the camera, instance and light
// animation of a sequence and for animation read from files (glTF samplers, BART keyframes).
#include <glm/glm.hpp>
#include <glm/gtc/quaternion.hpp>
#include <vector>

namespace dr::anim {

// cubic_spline is glTF's CUBICSPLINE: Hermite segments with explicit in/out tangents per key.
enum class Interpolation { step, linear, catmull_rom, kochanek_bartels, cubic_spline };

// Kochanek-Bartels tension, continuity and bias of one key; all zero is Catmull-Rom.
struct Tcb {
    float tension = 0, continuity = 0, bias = 0;
};

// Values keyed at times. T is float, glm::vec3 or std::vector<float> (morph weights: every key's
// vector of one length).
template <class T>
struct Keys {
    Interpolation interpolation = Interpolation::linear;
    // Non-decreasing. Equal times are a jump: at and after that time the later key holds, and the
    // spline tangents do not reach across it (each side ends as a curve's end does).
    std::vector<float> times;
    std::vector<T> values;
    std::vector<Tcb> tcb;                      // per key, kochanek_bartels only; empty = all zero
    std::vector<T> in_tangents, out_tangents;  // cubic_spline only, per key, units per second;
                                               // missing ones are zero

    bool empty() const { return times.empty(); }
    // Before the first key the first value, after the last key the last value.
    T at(float t) const;
};

extern template struct Keys<float>;
extern template struct Keys<glm::vec3>;
extern template struct Keys<std::vector<float>>;

// Unit quaternions keyed at times: step; linear is slerp along the shortest arc; catmull_rom and
// kochanek_bartels are a smooth spline through the keys (a cubic Bezier of slerps whose controls
// come from the Kochanek-Bartels tangents of the keys' logarithms; with two keys it is the
// slerp); cubic_spline is glTF's (the Hermite of the four components, normalised).
struct RotationKeys {
    Interpolation interpolation = Interpolation::linear;
    std::vector<float> times;
    std::vector<glm::quat> values;
    std::vector<Tcb> tcb;
    std::vector<glm::quat> in_tangents, out_tangents;  // cubic_spline only

    bool empty() const { return times.empty(); }
    glm::quat at(float t) const;
};

// Spherical interpolation along the shorter of the two arcs from a to b (unit quaternions).
glm::quat slerp_shortest(glm::quat a, glm::quat b, float s);

}  // namespace dr::anim
