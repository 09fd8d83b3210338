// Keyed curves (anim/curve.h) and transform motions (anim/motion.h) against analytic values: the
// linear segment, the step, the closed-form Catmull-Rom polynomial, Kochanek-Bartels limits
// (tension 1 is zero tangents, continuity -1 is straight segments), velocity continuity under
// uneven key spacing, the Hermite basis of glTF's cubic spline, the slerp's rotation angle, and
// the quaternion spline's keys and unit length.
#include <catch2/catch.hpp>
#include <cmath>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/quaternion.hpp>
#include <numbers>
#include <vector>

#include "anim/curve.h"
#include "anim/motion.h"

using namespace dr;
using namespace dr::anim;

namespace {

constexpr float kPi = std::numbers::pi_v<float>;

template <class T>
Keys<T> keys(Interpolation interp, std::vector<float> times, std::vector<T> values) {
    Keys<T> k;
    k.interpolation = interp;
    k.times = std::move(times);
    k.values = std::move(values);
    return k;
}

// The uniform Catmull-Rom segment from p1 to p2, written out as its cubic polynomial.
float catmull_rom(float p0, float p1, float p2, float p3, float s) {
    return 0.5f * (2 * p1 + (-p0 + p2) * s + (2 * p0 - 5 * p1 + 4 * p2 - p3) * s * s +
                   (-p0 + 3 * p1 - 3 * p2 + p3) * s * s * s);
}

// The angle of the rotation from a to b, in radians; by atan2, which unlike acos of the dot
// product keeps its precision for small angles.
float angle_between(const glm::quat& a, const glm::quat& b) {
    const glm::quat d = glm::conjugate(a) * b;
    return 2.f * std::atan2(glm::length(glm::vec3(d.x, d.y, d.z)), std::abs(d.w));
}

}  // namespace

TEST_CASE("a linear segment is a + s (b - a), held before the first and after the last key",
          "[curves]") {
    const Keys<float> k = keys<float>(Interpolation::linear, {1, 3}, {2, 6});
    CHECK(k.at(0) == 2.f);
    CHECK(k.at(1) == 2.f);
    CHECK(k.at(1.5f) == Approx(3.f));
    CHECK(k.at(2) == Approx(4.f));
    CHECK(k.at(3) == 6.f);
    CHECK(k.at(9) == 6.f);
    const Keys<glm::vec3> v =
        keys<glm::vec3>(Interpolation::linear, {0, 4}, {glm::vec3(0, 1, 2), glm::vec3(4, 1, -2)});
    const glm::vec3 p = v.at(1);
    CHECK(p.x == Approx(1.f));
    CHECK(p.y == 1.f);  // equal components stay exact
    CHECK(p.z == Approx(1.f));
}

TEST_CASE("a step holds each key until the next; at equal times the later key wins", "[curves]") {
    const Keys<float> k = keys<float>(Interpolation::step, {0, 1, 2}, {5, 7, 9});
    CHECK(k.at(0.99f) == 5.f);
    CHECK(k.at(1) == 7.f);
    CHECK(k.at(1.5f) == 7.f);
    CHECK(k.at(2.5f) == 9.f);
    const Keys<float> jump = keys<float>(Interpolation::linear, {0, 1, 1, 2}, {0, 1, 10, 20});
    CHECK(jump.at(0.5f) == Approx(0.5f));
    CHECK(jump.at(1) == 10.f);
    CHECK(jump.at(1.5f) == Approx(15.f));
}

TEST_CASE("Catmull-Rom passes through its keys and is the closed-form polynomial between them",
          "[curves]") {
    const std::vector<float> p = {0, 2, -1, 3, 5};
    for (Interpolation interp : {Interpolation::catmull_rom, Interpolation::kochanek_bartels}) {
        Keys<float> k = keys<float>(interp, {0, 1, 2, 3, 4}, p);
        if (interp == Interpolation::kochanek_bartels) k.tcb.assign(5, Tcb{0, 0, 0});
        for (size_t i = 0; i < p.size(); ++i) CHECK(k.at(float(i)) == p[i]);
        for (int seg = 1; seg <= 2; ++seg)
            for (float s : {0.25f, 0.5f, 0.75f})
                CHECK(k.at(float(seg) + s) ==
                      Approx(catmull_rom(p[seg - 1], p[seg], p[seg + 1], p[seg + 2], s))
                          .margin(1e-5));
    }
}

TEST_CASE("two spline keys are a straight segment", "[curves]") {
    for (Interpolation interp : {Interpolation::catmull_rom, Interpolation::kochanek_bartels}) {
        const Keys<float> k = keys<float>(interp, {0, 2}, {1, 5});
        for (float t : {0.3f, 1.f, 1.7f}) CHECK(k.at(t) == Approx(1 + 2 * t));
    }
}

TEST_CASE("Kochanek-Bartels limits: tension 1 has zero tangents, continuity -1 straight segments",
          "[curves]") {
    const std::vector<float> p = {0, 2, -1, 3};
    Keys<float> k = keys<float>(Interpolation::kochanek_bartels, {0, 1, 2, 3}, p);
    k.tcb.assign(4, Tcb{1, 0, 0});
    for (int seg = 0; seg < 3; ++seg)
        for (float s : {0.2f, 0.5f, 0.9f}) {
            const float ease = 3 * s * s - 2 * s * s * s;  // Hermite h01 with zero tangents
            CHECK(k.at(float(seg) + s) == Approx(p[seg] + ease * (p[seg + 1] - p[seg])));
        }
    k.tcb.assign(4, Tcb{0, -1, 0});
    for (int seg = 0; seg < 3; ++seg)
        for (float s : {0.2f, 0.5f, 0.9f})
            CHECK(k.at(float(seg) + s) == Approx(p[seg] + s * (p[seg + 1] - p[seg])).margin(1e-5));
}

TEST_CASE("Catmull-Rom under uneven key spacing has the same velocity on both sides of a key",
          "[curves]") {
    const Keys<float> k = keys<float>(Interpolation::catmull_rom, {0, 0.5f, 2.5f, 3}, {0, 1, 4, 2});
    // One-sided differences of second order, each within its own segment.
    const float e = 1e-2f;
    for (float key : {0.5f, 2.5f}) {
        const float left = (3 * k.at(key) - 4 * k.at(key - e) + k.at(key - 2 * e)) / (2 * e);
        const float right = (-3 * k.at(key) + 4 * k.at(key + e) - k.at(key + 2 * e)) / (2 * e);
        CHECK(left == Approx(right).epsilon(0.01));
    }
}

TEST_CASE("glTF's cubic spline is the Hermite basis with tangents scaled by the key spacing",
          "[curves]") {
    Keys<glm::vec3> k = keys<glm::vec3>(Interpolation::cubic_spline, {1, 3},
                                        {glm::vec3(0, 1, 2), glm::vec3(4, -1, 0)});
    k.in_tangents = {glm::vec3(9), glm::vec3(-1, 2, 0.5f)};
    k.out_tangents = {glm::vec3(3, 0, -2), glm::vec3(9)};
    const float h = 2;
    for (float s : {0.f, 0.25f, 0.5f, 0.8f}) {
        const float h00 = 2 * s * s * s - 3 * s * s + 1, h10 = s * s * s - 2 * s * s + s;
        const float h01 = -2 * s * s * s + 3 * s * s, h11 = s * s * s - s * s;
        const glm::vec3 want = h00 * k.values[0] + h10 * h * k.out_tangents[0] + h01 * k.values[1] +
                               h11 * h * k.in_tangents[1];
        const glm::vec3 got = k.at(1 + h * s);
        for (int c = 0; c < 3; ++c) CHECK(got[c] == Approx(want[c]).margin(1e-5));
    }
}

TEST_CASE("weight vectors interpolate component by component", "[curves]") {
    const Keys<std::vector<float>> k = keys<std::vector<float>>(
        Interpolation::linear, {0, 1}, {std::vector<float>{0, 1, 2}, std::vector<float>{1, 1, 0}});
    const std::vector<float> w = k.at(0.25f);
    REQUIRE(w.size() == 3);
    CHECK(w[0] == Approx(0.25f));
    CHECK(w[1] == 1.f);
    CHECK(w[2] == Approx(1.5f));
}

TEST_CASE("slerp turns by the fraction of the angle about the same axis, along the short arc",
          "[curves]") {
    const glm::vec3 axis = glm::normalize(glm::vec3(1, 2, -0.5f));
    const float theta = 2.2f;
    const glm::quat a = glm::angleAxis(0.4f, glm::vec3(0, 0, 1));
    const glm::quat b = glm::angleAxis(theta, axis) * a;
    for (float s : {0.f, 0.1f, 0.5f, 0.9f, 1.f}) {
        const glm::quat q = slerp_shortest(a, b, s);
        const glm::quat want = glm::angleAxis(s * theta, axis) * a;
        CHECK(angle_between(q, want) < 1e-3f);
        CHECK(angle_between(a, q) == Approx(s * theta).margin(1e-3));
        CHECK(glm::length(q) == Approx(1.f));
        // -b is the same rotation; the short arc does not go the long way round.
        CHECK(angle_between(slerp_shortest(a, -b, s), want) < 1e-3f);
    }
    RotationKeys k;
    k.times = {0, 2};
    k.values = {a, b};
    CHECK(angle_between(k.at(0.5f), glm::angleAxis(0.25f * theta, axis) * a) < 1e-3f);
}

TEST_CASE("the rotation spline passes through its keys at unit length, two keys being the slerp",
          "[curves]") {
    RotationKeys k;
    k.times = {0, 1, 2.5f, 3, 4};
    k.values = {glm::angleAxis(0.f, glm::vec3(0, 1, 0)), glm::angleAxis(1.f, glm::vec3(0, 1, 0)),
                glm::angleAxis(2.f, glm::normalize(glm::vec3(1, 1, 0))),
                -glm::angleAxis(2.5f, glm::vec3(1, 0, 0)),
                glm::angleAxis(0.3f, glm::vec3(0, 0, 1))};
    for (Interpolation interp : {Interpolation::catmull_rom, Interpolation::kochanek_bartels}) {
        k.interpolation = interp;
        k.tcb = interp == Interpolation::kochanek_bartels
                    ? std::vector<Tcb>(5, Tcb{0.3f, -0.2f, 0.4f})
                    : std::vector<Tcb>{};
        for (size_t i = 0; i < k.times.size(); ++i)
            CHECK(angle_between(k.at(k.times[i]), k.values[i]) < 1e-3f);
        glm::quat last = k.at(0);
        for (float t = 0; t <= 4.f; t += 0.01f) {
            const glm::quat q = k.at(t);
            CHECK(glm::length(q) == Approx(1.f).margin(1e-5));
            CHECK(angle_between(q, last) < 0.1f);  // no jumps between near times
            last = q;
        }
    }
    RotationKeys two;
    two.interpolation = Interpolation::catmull_rom;
    two.times = {0, 1};
    two.values = {k.values[1], k.values[2]};
    for (float s : {0.2f, 0.5f, 0.7f})
        CHECK(angle_between(two.at(s), slerp_shortest(two.values[0], two.values[1], s)) < 1e-3f);
}

TEST_CASE("a TRS motion is translate * rotate * scale; a spin turns about its centre", "[curves]") {
    Keys<glm::vec3> tr =
        keys<glm::vec3>(Interpolation::linear, {0, 1}, {glm::vec3(0), glm::vec3(2, 4, 6)});
    RotationKeys ro;
    ro.times = {0, 1};
    ro.values = {glm::quat(1, 0, 0, 0), glm::angleAxis(kPi / 2, glm::vec3(0, 0, 1))};
    Keys<glm::vec3> sc = keys<glm::vec3>(Interpolation::step, {0}, {glm::vec3(2, 3, 4)});
    const auto m = make_trs_motion(tr, ro, sc);
    const glm::mat4 want = glm::translate(glm::mat4(1), glm::vec3(1, 2, 3)) *
                           glm::mat4_cast(glm::angleAxis(kPi / 4, glm::vec3(0, 0, 1))) *
                           glm::scale(glm::mat4(1), glm::vec3(2, 3, 4));
    const glm::mat4 got = m->at(0.5f);
    for (int c = 0; c < 4; ++c)
        for (int r = 0; r < 4; ++r) CHECK(got[c][r] == Approx(want[c][r]).margin(1e-5));
    CHECK(make_trs_motion({}, {}, {})->at(3) == glm::mat4(1));

    const auto spin = make_spin_motion(glm::vec3(0, 0, 2), kPi, glm::vec3(1, 1, 0));
    const glm::vec3 on_axis = glm::vec3(spin->at(0.3f) * glm::vec4(1, 1, 5, 1));
    CHECK(glm::length(on_axis - glm::vec3(1, 1, 5)) < 1e-5f);
    const glm::vec3 p = glm::vec3(spin->at(0.5f) * glm::vec4(2, 1, 0, 1));  // a quarter turn
    CHECK(glm::length(p - glm::vec3(1, 2, 0)) < 1e-5f);
}

TEST_CASE("glTF's cubic spline of rotations is the normalised Hermite of the four components",
          "[curves]") {
    RotationKeys k;
    k.interpolation = Interpolation::cubic_spline;
    k.times = {0, 0.5f};
    k.values = {glm::angleAxis(0.3f, glm::vec3(1, 0, 0)), glm::angleAxis(1.4f, glm::vec3(0, 1, 0))};
    k.in_tangents = {glm::quat(0, 0, 0, 0), glm::quat(0.2f, 0.1f, -0.3f, 0.4f)};
    k.out_tangents = {glm::quat(-0.1f, 0.5f, 0.2f, 0), glm::quat(0, 0, 0, 0)};
    for (float s : {0.f, 0.3f, 0.6f, 1.f}) {
        const float h00 = 2 * s * s * s - 3 * s * s + 1, h10 = s * s * s - 2 * s * s + s;
        const float h01 = -2 * s * s * s + 3 * s * s, h11 = s * s * s - s * s;
        const glm::quat sum = k.values[0] * h00 + k.out_tangents[0] * (h10 * 0.5f) +
                              k.values[1] * h01 + k.in_tangents[1] * (h11 * 0.5f);
        const glm::quat want = glm::normalize(sum), got = k.at(0.5f * s);
        CHECK(std::abs(glm::dot(got, want)) == Approx(1.f).margin(1e-6));
        CHECK(glm::length(got) == Approx(1.f));
    }
}
