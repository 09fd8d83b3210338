// The deformer library (anim/) against analytic oracles: zero amplitude is the identity bit for
// bit, each procedural deformer matches its documented formula, skinning matches hand-composed
// transforms, keyframe playback hits its keys exactly, explode separates rigid triangles, refit
// stays exact under every deformer, and every deformer is a pure function of t for any thread
// count.
#include <tbb/global_control.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <cstring>
#include <functional>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/quaternion.hpp>
#include <map>
#include <memory>
#include <numbers>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "anim/deformer.h"
#include "anim/keyframes.h"
#include "anim/playback.h"
#include "anim/procedural.h"
#include "anim/skinning.h"
#include "bvh/mesh_bvh.h"
#include "bvh/metrics.h"
#include "test_support.h"

using namespace dr;

namespace {

constexpr float kPi = std::numbers::pi_v<float>;
constexpr double kTauD = 2.0 * std::numbers::pi;

using Points = std::vector<glm::vec3>;
using drtest::bit_differences;
using drtest::max_error;

Points run(const anim::Deformer& d, const Points& rest, const anim::RestInfo& info, float t) {
    Points out = rest;
    d.apply(out, info, t);
    return out;
}

Points run_list(const anim::DeformerList& list, const Points& rest, const anim::RestInfo& info,
                float t) {
    Points out(rest.size());
    anim::deform(rest, info, list, t, out);
    return out;
}

float max_error(const glm::vec3& a, const glm::vec3& b) {
    const glm::vec3 d = glm::abs(a - b);
    return std::max({d.x, d.y, d.z});
}

float max_error(const glm::mat4& a, const glm::mat4& b) {
    float e = 0;
    for (int c = 0; c < 4; ++c)
        for (int r = 0; r < 4; ++r) e = std::max(e, std::abs(a[c][r] - b[c][r]));
    return e;
}

glm::vec3 unit_axis(int a) {
    glm::vec3 v(0);
    v[a] = 1.f;
    return v;
}

// A welded icosphere moved off the origin and stretched, so the rest centre and extents are not
// trivial.
TriangleMesh off_centre_sphere(int level) {
    TriangleMesh m = make_icosphere(level);
    for (auto& p : m.rest) p = p * glm::vec3(1.3f, 0.8f, 1.1f) + glm::vec3(0.3f, -0.7f, 1.1f);
    m.current = m.rest;
    return m;
}

Points random_points(size_t n, uint32_t seed, const glm::vec3& lo, const glm::vec3& hi) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(0.f, 1.f);
    Points out(n);
    for (auto& p : out) p = lo + glm::vec3(u(rng), u(rng), u(rng)) * (hi - lo);
    return out;
}

// A skinning deformer over the chain rig for `mesh`.
std::unique_ptr<anim::Deformer> make_chain(const TriangleMesh& mesh,
                                           const anim::ChainRigParams& p) {
    auto skin = std::make_shared<anim::Skin>(anim::make_chain_rig(mesh, p));
    return anim::make_skinning(std::move(skin), 0, anim::Playback{}, mesh.rest);
}

// A morph track through `shapes` at times 0, period, 2 period, ...
std::unique_ptr<anim::Deformer> make_morph(std::vector<Points> shapes, float period,
                                           bool loop = true) {
    auto track = std::make_shared<anim::KeyframeTrack>();
    for (size_t i = 0; i < shapes.size(); ++i) track->times.push_back(period * float(i));
    track->shapes = std::move(shapes);
    anim::Playback playback;
    playback.loop = loop;
    return anim::make_keyframes(std::move(track), playback);
}

// Shapes of `rest`'s topology, for morphs: squashed, sheared and rippled copies.
std::vector<Points> morph_shapes(const Points& rest) {
    std::vector<Points> shapes{rest};
    Points a = rest, b = rest, c = rest;
    for (auto& p : a) p = p * glm::vec3(1.3f, 0.7f, 1.f);
    for (auto& p : b) p = p + glm::vec3(0.4f * p.y, 0.f, -0.2f * p.x);
    for (auto& p : c) p = p + 0.1f * glm::vec3(std::sin(5 * p.y), std::cos(3 * p.z), 0.f);
    shapes.push_back(std::move(a));
    shapes.push_back(std::move(b));
    shapes.push_back(std::move(c));
    shapes.push_back(rest);
    return shapes;
}

// A skin of identity joints (a root and two children), with channels keyed to the identity, and
// each vertex blended between them by normalized_weights.
std::shared_ptr<anim::Skin> identity_skin(size_t vertices, bool blended) {
    auto skin = std::make_shared<anim::Skin>();
    for (int j = 0; j < 3; ++j) {
        anim::Joint joint;
        joint.name = "j" + std::to_string(j);
        joint.parent = j - 1;
        skin->joints.push_back(joint);
    }
    anim::Clip clip;
    clip.name = "still";
    clip.duration = 2.f;
    for (int j = 0; j < 3; ++j) {
        anim::Channel ch;
        ch.position_times = {0.f, 2.f};
        ch.positions = {glm::vec3(0), glm::vec3(0)};
        ch.rotation_times = {0.f, 1.f, 2.f};
        ch.rotations = {glm::quat(1, 0, 0, 0), glm::quat(1, 0, 0, 0), glm::quat(1, 0, 0, 0)};
        ch.scale_times = {0.f, 2.f};
        ch.scales = {glm::vec3(1), glm::vec3(1)};
        clip.channels.push_back(ch);
    }
    skin->clips.push_back(clip);
    std::mt19937 rng(11);
    std::uniform_real_distribution<float> u(0.05f, 1.f);
    for (size_t i = 0; i < vertices; ++i)
        skin->weights.push_back(
            blended ? anim::normalized_weights({{0, u(rng)}, {1, u(rng)}, {2, u(rng)}}, 0)
                    : anim::normalized_weights({{uint32_t(i % 3), 1.f}}, 0));
    return skin;
}

struct Named {
    std::string name;
    std::function<std::unique_ptr<anim::Deformer>()> make;
};

}  // namespace

// ---------------------------------------------------------------------------------------------
// 1. Zero amplitude is the identity

TEST_CASE("every deformer at zero amplitude is the identity, bit for bit", "[anim]") {
    const TriangleMesh mesh = off_centre_sphere(3);
    const TriangleMesh loose = anim::unweld(mesh);
    const TriangleMesh torus = make_torus(1.f, 0.3f, 40, 20);
    const TriangleMesh plane = make_plane(3.f, 1.f, 60, 20);
    const std::vector<float> times{0.f, 0.1f, 0.37f, 0.5f, 1.25f, 2.9f, 7.f};

    struct Case {
        std::string name;
        const TriangleMesh* mesh;
        std::unique_ptr<anim::Deformer> d;
    };
    std::vector<Case> cases;
    auto add = [&](std::string name, const TriangleMesh& m, std::unique_ptr<anim::Deformer> d) {
        cases.push_back({std::move(name), &m, std::move(d)});
    };
    for (int a = 0; a < 3; ++a) {
        add("wave amplitude 0 along " + std::to_string(a), mesh,
            anim::make_wave({0.f, 0.3f, 2.f, a, (a + 1) % 3}));
        add("twist rate 0 axis " + std::to_string(a), mesh, anim::make_twist({0.f, 0.5f, a}));
        add("twist rate 0 frequency 0 axis " + std::to_string(a), mesh,
            anim::make_twist({0.f, 0.f, a}));
        add("bend angle 0 along " + std::to_string(a), mesh,
            anim::make_bend({0.f, 0.5f, a, (a + 2) % 3}));
        add("bend angle 0 frequency 0 along " + std::to_string(a), mesh,
            anim::make_bend({0.f, 0.f, a, (a + 1) % 3}));
        add("taper amount 0 axis " + std::to_string(a), mesh, anim::make_taper({0.f, 0.5f, a}));
        add("taper amount 0 frequency 0 axis " + std::to_string(a), mesh,
            anim::make_taper({0.f, 0.f, a}));
    }
    add("pulse amount 0", mesh, anim::make_pulse({0.f, 1.f}));
    add("pulse amount 0 frequency 0", mesh, anim::make_pulse({0.f, 0.f}));
    add("noise amplitude 0", mesh, anim::make_noise({0.f, 4.f, 1.f}));
    {
        anim::ExplodeParams p;
        p.speed = 0.f;
        p.spin = 0.f;
        p.gravity = 0.f;
        p.start = 0.f;
        add("explode speed 0 spin 0 gravity 0", loose, anim::make_explode(p, loose));
    }
    for (int bones : {1, 6, 17}) {
        anim::ChainRigParams p;
        p.bones = bones;
        p.amplitude = 0.f;
        add("chain amplitude 0, " + std::to_string(bones) + " bones", mesh, make_chain(mesh, p));
        add("chain amplitude 0 on a torus, " + std::to_string(bones) + " bones", torus,
            make_chain(torus, p));
        add("chain amplitude 0 on a plane, " + std::to_string(bones) + " bones", plane,
            make_chain(plane, p));
    }
    add("skinning with identity joints, one joint per vertex", mesh,
        anim::make_skinning(identity_skin(mesh.vertex_count(), false), 0, anim::Playback{},
                            mesh.rest));

    for (const Case& c : cases) {
        const anim::RestInfo info = anim::measure_rest(c.mesh->rest);
        for (float t : times) {
            INFO(c.name << " at t = " << t);
            CHECK(bit_differences(run(*c.d, c.mesh->rest, info, t), c.mesh->rest) == 0);
        }
    }
}

// A morph whose targets all equal the rest shape must leave it alone: keyframes blend as
// a + w (b - a), which for a == b is exactly a (glm::mix's a (1 - w) + b w is not).
TEST_CASE("morph to targets equal to the rest shape is the identity, bit for bit",
          "[anim][keyframes]") {
    const TriangleMesh mesh = off_centre_sphere(3);
    const anim::RestInfo info = anim::measure_rest(mesh.rest);
    const auto d = make_morph({mesh.rest, mesh.rest, mesh.rest, mesh.rest}, 0.4f);
    for (float t : {0.f, 0.1f, 0.37f, 0.4f, 0.5f, 1.25f, 2.9f, 7.f}) {
        INFO("t = " << t);
        const Points out = run(*d, mesh.rest, info, t);
        CHECK(max_error(out, mesh.rest) < 1e-6f);
        CHECK(bit_differences(out, mesh.rest) == 0);
    }
}

// Identity joints blended with weights that sum to 1 only up to rounding: LBS then scales each
// point by the rounded weight sum, so a blended identity skin is the identity to within float
// rounding (bit-exact identity is promised only where one joint has all the weight, as in the
// chain rig at amplitude 0, tested above).
TEST_CASE("skinning with identity joints blended over several joints is the identity to rounding",
          "[anim][skinning]") {
    const TriangleMesh mesh = off_centre_sphere(3);
    const anim::RestInfo info = anim::measure_rest(mesh.rest);
    auto d = anim::make_skinning(identity_skin(mesh.vertex_count(), true), 0, anim::Playback{},
                                 mesh.rest);
    for (float t : {0.f, 0.5f, 1.3f}) {
        INFO("t = " << t);
        const Points out = run(*d, mesh.rest, info, t);
        CHECK(max_error(out, mesh.rest) < 1e-5f);
    }
}

// ---------------------------------------------------------------------------------------------
// 2. Analytic oracles for the procedural deformers

TEST_CASE("twist by 90 degrees rotates a point at height h to its rotated position", "[anim]") {
    // Rest centre (1, 0, 0.5).
    const anim::RestInfo rest{{-1.f, -2.f, -0.5f}, {3.f, 2.f, 1.5f}};
    const glm::vec3 c = rest.center();
    const float h = 0.8f;
    for (int a = 0; a < 3; ++a) {
        INFO("axis " << a);
        const auto d = anim::make_twist({(kPi / 2) / h, 0.f, a});
        glm::vec3 offset(0.3f, -0.45f, 0.7f);
        offset[a] = h;
        Points pts{c + offset};
        // A point on the axis does not move; a point at -h turns the other way.
        glm::vec3 on_axis(0);
        on_axis[a] = h;
        pts.push_back(c + on_axis);
        glm::vec3 below = offset;
        below[a] = -h;
        pts.push_back(c + below);
        for (float t : {0.f, 0.6f, 3.f}) {
            // frequency 0: the same at every time.
            const Points out = run(*d, pts, rest, t);
            const glm::quat q = glm::angleAxis(kPi / 2, unit_axis(a));
            const glm::quat qb = glm::angleAxis(-kPi / 2, unit_axis(a));
            CHECK(max_error(out[0], c + q * offset) < 1e-5f);
            CHECK(max_error(out[1], c + on_axis) < 1e-5f);
            CHECK(max_error(out[2], c + qb * below) < 1e-5f);
        }
    }
    SECTION("with an oscillation: angle = rate * (h - centre) * sin(2 pi f t)") {
        const Points pts = random_points(200, 5, rest.min, rest.max);
        for (int a = 0; a < 3; ++a)
            for (float t : {0.1f, 0.35f, 0.8f}) {
                INFO("axis " << a << " t " << t);
                const float rate = 1.7f, f = 0.5f;
                const Points out = run(*anim::make_twist({rate, f, a}), pts, rest, t);
                Points expected;
                for (const glm::vec3& p : pts) {
                    const float angle =
                        float(rate * (p[a] - c[a]) * std::sin(kTauD * double(f) * double(t)));
                    expected.push_back(c + glm::angleAxis(angle, unit_axis(a)) * (p - c));
                }
                CHECK(max_error(out, expected) < 1e-5f);
            }
    }
}

TEST_CASE("wave matches its formula", "[anim]") {
    const anim::RestInfo rest{{-1.f, -1.f, -1.f}, {2.f, 1.f, 1.f}};
    const Points pts = random_points(300, 7, rest.min, rest.max);
    for (int along = 0; along < 3; ++along)
        for (int displace = 0; displace < 3; ++displace) {
            if (along == displace) continue;
            const anim::WaveParams p{0.12f, 0.7f, 1.5f, along, displace};
            for (float t : {0.f, 0.25f, 1.1f}) {
                INFO("along " << along << " displace " << displace << " t " << t);
                const Points out = run(*anim::make_wave(p), pts, rest, t);
                Points expected = pts;
                for (glm::vec3& q : expected)
                    q[displace] +=
                        float(double(p.amplitude) *
                              std::sin(kTauD * (double(q[along]) - double(p.speed) * double(t)) /
                                       double(p.wavelength)));
                CHECK(max_error(out, expected) < 1e-5f);
            }
        }
}

TEST_CASE("bend keeps arc length: the axis maps onto a circle of radius 1/k at angle k x",
          "[anim]") {
    // Rest centre (0.5, 0, -1), extent 4 along y.
    const anim::RestInfo rest{{-0.5f, -2.f, -2.f}, {1.5f, 2.f, 0.f}};
    const glm::vec3 c = rest.center();
    struct Case {
        float angle, frequency, t;
        int along, toward;
    };
    for (const Case& k :
         {Case{1.2f, 0.f, 0.f, 1, 0}, Case{-0.9f, 0.f, 0.f, 1, 2}, Case{2.f, 0.5f, 0.3f, 1, 0},
          Case{1.5f, 0.f, 0.f, 0, 1}, Case{3.f, 0.f, 0.f, 2, 1}}) {
        INFO("angle " << k.angle << " frequency " << k.frequency << " t " << k.t << " along "
                      << k.along << " toward " << k.toward);
        const int a = k.along, b = k.toward, other = 3 - a - b;
        const float L = rest.extent()[a];
        const float s = k.frequency == 0.f ? 1.f : std::sin(2 * kPi * k.frequency * k.t);
        const float curvature = k.angle * s / L, r = 1.f / curvature;
        const glm::vec3 arc_centre = c + r * unit_axis(b);
        const auto d = anim::make_bend({k.angle, k.frequency, a, b});
        for (float x : {-0.5f * L, -0.7f, 0.f, 0.3f, 1.1f, 0.5f * L}) {
            for (float y : {0.f, 0.25f, -0.4f}) {
                INFO("x " << x << " y " << y);
                glm::vec3 p = c + x * unit_axis(a) + y * unit_axis(b);
                p[other] += 0.37f;
                const glm::vec3 q = run(*d, {p}, rest, k.t)[0];
                // Circle of radius r - y about the arc's centre, at angle k x from the centre.
                const float theta = curvature * x;
                const glm::vec3 expected =
                    arc_centre +
                    (r - y) * (std::sin(theta) * unit_axis(a) - std::cos(theta) * unit_axis(b)) +
                    (p[other] - arc_centre[other]) * unit_axis(other);
                CHECK(max_error(q, expected) < 1e-5f);
                glm::vec3 rel = q - arc_centre;
                rel[other] = 0;
                CHECK(glm::length(rel) == Approx(std::abs(r - y)).epsilon(1e-5));
                CHECK(q[other] == p[other]);
                if (y == 0.f) {
                    // Arc length from the rest centre (which stays put) equals x.
                    const glm::vec3 from = c - arc_centre;
                    glm::vec3 to = rel;
                    const float cosang = glm::dot(glm::normalize(from), glm::normalize(to));
                    const float arc = std::abs(r) * std::acos(std::clamp(cosang, -1.f, 1.f));
                    CHECK(arc == Approx(std::abs(x)).margin(1e-4));
                }
            }
        }
        // The whole rest extent turns by angle * s: the tangents at the two ends differ by it.
        // (Chords of length eps at the two ends, whose midpoints are L - eps apart along the arc.)
        const float eps = 1e-2f;
        auto chord = [&](float x) {
            return glm::normalize(run(*d, {c + (x + eps) * unit_axis(a)}, rest, k.t)[0] -
                                  run(*d, {c + x * unit_axis(a)}, rest, k.t)[0]);
        };
        const float turn =
            std::acos(std::clamp(glm::dot(chord(-0.5f * L), chord(0.5f * L - eps)), -1.f, 1.f));
        const float expected_turn = std::abs(curvature) * (L - eps);
        CHECK(turn == Approx(std::min(expected_turn, 2 * kPi - expected_turn)).margin(1e-3));
        CHECK(std::abs(curvature) * L == Approx(std::abs(k.angle * s)));
    }
}

TEST_CASE("pulse scales distances from the rest centre by 1 + amount sin(2 pi f t)", "[anim]") {
    const anim::RestInfo rest{{-1.f, 0.f, 2.f}, {3.f, 1.f, 4.f}};
    const glm::vec3 c = rest.center();
    const Points pts = random_points(200, 9, rest.min - 1.f, rest.max + 1.f);
    for (float amount : {0.3f, -0.6f, 2.f})
        for (float t : {0.1f, 0.4f, 0.9f}) {
            const float freq = 1.3f;
            const float scale = float(1.0 + double(amount) * std::sin(kTauD * freq * double(t)));
            INFO("amount " << amount << " t " << t << " scale " << scale);
            const Points out = run(*anim::make_pulse({amount, freq}), pts, rest, t);
            Points expected;
            for (const glm::vec3& p : pts) expected.push_back(c + scale * (p - c));
            CHECK(max_error(out, expected) < 1e-5f);
            for (size_t i = 0; i < pts.size(); ++i)
                CHECK(glm::length(out[i] - c) ==
                      Approx(std::abs(scale) * glm::length(pts[i] - c)).margin(1e-5));
        }
}

TEST_CASE("taper scales cross-sections by 1 + amount (h - centre) / extent s(t)", "[anim]") {
    const anim::RestInfo rest{{-1.f, -3.f, 0.f}, {1.f, 1.f, 2.f}};
    const glm::vec3 c = rest.center();
    const Points pts = random_points(200, 13, rest.min, rest.max);
    struct Case {
        float amount, frequency, t;
    };
    for (int a = 0; a < 3; ++a)
        for (const Case& k :
             {Case{0.6f, 0.5f, 0.35f}, Case{-1.5f, 0.f, 0.f}, Case{1.9f, 2.f, 0.1f}}) {
            INFO("axis " << a << " amount " << k.amount << " f " << k.frequency << " t " << k.t);
            const float s = k.frequency == 0.f ? 1.f : std::sin(2 * kPi * k.frequency * k.t);
            const float L = rest.extent()[a];
            const Points out = run(*anim::make_taper({k.amount, k.frequency, a}), pts, rest, k.t);
            Points expected;
            for (const glm::vec3& p : pts) {
                const float f = 1.f + k.amount * (p[a] - c[a]) / L * s;
                glm::vec3 q = c + f * (p - c);
                q[a] = p[a];
                expected.push_back(q);
            }
            CHECK(max_error(out, expected) < 1e-5f);
            bool axial_kept = true;
            for (size_t i = 0; i < pts.size(); ++i) axial_kept &= out[i][a] == pts[i][a];
            CHECK(axial_kept);
        }
}

// ---------------------------------------------------------------------------------------------
// 3. Skinning

TEST_CASE("a one-joint skin applies its keyed transform to every rest position",
          "[anim][skinning]") {
    const glm::vec3 T(0.5f, -1.25f, 2.f);
    const glm::quat R = glm::angleAxis(0.83f, glm::normalize(glm::vec3(1, 2, -0.5f)));
    const glm::vec3 S(1.5f, 0.75f, 2.f);
    auto skin = std::make_shared<anim::Skin>();
    anim::Joint joint;
    joint.name = "root";
    // A rest transform the channel overrides entirely.
    joint.rest_local = glm::translate(glm::mat4(1), glm::vec3(9, 9, 9));
    skin->joints.push_back(joint);
    anim::Clip clip;
    clip.duration = 2.f;
    anim::Channel ch;
    ch.position_times = {0.5f};
    ch.positions = {T};
    ch.rotation_times = {0.f};
    ch.rotations = {R};
    ch.scale_times = {1.f};
    ch.scales = {S};
    clip.channels.push_back(ch);
    skin->clips.push_back(clip);
    const TriangleMesh mesh = off_centre_sphere(2);
    for (size_t i = 0; i < mesh.vertex_count(); ++i)
        skin->weights.push_back(anim::normalized_weights({}, 0));
    const auto d = anim::make_skinning(skin, 0, anim::Playback{}, mesh.rest);
    Points expected;
    for (const glm::vec3& p : mesh.rest) expected.push_back(T + R * (S * p));
    const anim::RestInfo info = anim::measure_rest(mesh.rest);
    for (float t : {0.f, 0.3f, 1.f, 1.9f, 5.5f}) {
        INFO("t = " << t);
        // Whatever the input points, skinning reads its own rest positions.
        Points scrambled(mesh.vertex_count(), glm::vec3(42.f));
        d->apply(scrambled, info, t);
        CHECK(max_error(scrambled, expected) < 1e-5f);
    }
}

TEST_CASE("pose: slerp at a midpoint between rotation keys equals glm::slerp", "[anim][skinning]") {
    anim::Skin skin;
    anim::Joint root;
    root.name = "root";
    skin.joints.push_back(root);
    anim::Joint child;
    child.name = "child";
    child.parent = 0;
    child.rest_local = glm::translate(glm::mat4(1), glm::vec3(0, 1, 0));
    child.inverse_bind = glm::translate(glm::mat4(1), glm::vec3(0, -1, 0));
    skin.joints.push_back(child);
    const glm::quat q0 = glm::angleAxis(0.3f, glm::normalize(glm::vec3(1, 2, 3)));
    const glm::quat q1 = glm::angleAxis(2.1f, glm::normalize(glm::vec3(-1, 0.5f, 0.2f)));
    anim::Clip clip;
    clip.duration = 2.f;
    anim::Channel ch;
    ch.rotation_times = {0.f, 2.f};
    ch.rotations = {q0, q1};
    ch.position_times = {0.f, 2.f};
    ch.positions = {glm::vec3(0), glm::vec3(2, 4, -6)};
    clip.channels.push_back(ch);
    clip.channels.push_back({});  // the child keeps its rest transform
    for (float time : {1.f, 0.5f, 1.5f}) {
        const float w = time / 2.f;
        INFO("clip time " << time);
        const std::vector<glm::mat4> m = anim::pose(skin, clip, time);
        REQUIRE(m.size() == 2);
        const glm::mat4 root_expected = glm::translate(glm::mat4(1), w * glm::vec3(2, 4, -6)) *
                                        glm::mat4_cast(glm::slerp(q0, q1, w));
        CHECK(max_error(m[0], root_expected) < 1e-5f);
        // The child: root * rest_local * inverse_bind.
        CHECK(max_error(m[1], root_expected * child.rest_local * child.inverse_bind) < 1e-5f);
    }
    // At the keys themselves, the keys.
    CHECK(max_error(anim::pose(skin, clip, 0.f)[0], glm::mat4_cast(q0)) < 1e-6f);
    CHECK(max_error(anim::pose(skin, clip, 2.f)[0],
                    glm::translate(glm::mat4(1), glm::vec3(2, 4, -6)) * glm::mat4_cast(q1)) <
          1e-5f);
}

TEST_CASE("normalized_weights keeps the four largest, sums to 1, binds weightless to fallback",
          "[anim][skinning]") {
    SECTION("six influences: the four largest survive") {
        const anim::VertexWeights w = anim::normalized_weights(
            {{0, 0.1f}, {1, 0.5f}, {2, 0.05f}, {3, 0.3f}, {4, 0.2f}, {5, 0.4f}}, 9);
        std::map<uint32_t, float> kept;
        for (int k = 0; k < 4; ++k)
            if (w.weight[k] > 0) kept[w.joint[k]] += w.weight[k];
        REQUIRE(kept.size() == 4);
        CHECK(kept.count(1));
        CHECK(kept.count(5));
        CHECK(kept.count(3));
        CHECK(kept.count(4));
        CHECK(kept[1] == Approx(0.5 / 1.4));
        CHECK(kept[5] == Approx(0.4 / 1.4));
        CHECK(kept[3] == Approx(0.3 / 1.4));
        CHECK(kept[4] == Approx(0.2 / 1.4));
        CHECK(w.weight.x + w.weight.y + w.weight.z + w.weight.w == Approx(1).epsilon(1e-6));
    }
    SECTION("two influences: two slots used, the rest weigh nothing") {
        const anim::VertexWeights w = anim::normalized_weights({{7, 2.f}, {3, 6.f}}, 0);
        std::map<uint32_t, float> kept;
        for (int k = 0; k < 4; ++k)
            if (w.weight[k] > 0) kept[w.joint[k]] += w.weight[k];
        REQUIRE(kept.size() == 2);
        CHECK(kept[3] == Approx(0.75));
        CHECK(kept[7] == Approx(0.25));
    }
    SECTION("no weight at all: bound fully to the fallback joint") {
        for (const auto& influences : std::vector<std::vector<std::pair<uint32_t, float>>>{
                 {}, {{2, 0.f}, {5, 0.f}}, {{2, -1.f}}}) {
            INFO("influences " << influences.size());
            const anim::VertexWeights w = anim::normalized_weights(influences, 6);
            CHECK(w.joint.x == 6u);
            CHECK(w.weight.x == 1.f);
            CHECK(w.weight.y == 0.f);
            CHECK(w.weight.z == 0.f);
            CHECK(w.weight.w == 0.f);
        }
    }
    SECTION("random influences always sum to 1") {
        std::mt19937 rng(3);
        std::uniform_real_distribution<float> u(0.f, 10.f);
        std::uniform_int_distribution<int> count(1, 9);
        for (int i = 0; i < 500; ++i) {
            std::vector<std::pair<uint32_t, float>> inf;
            const int n = count(rng);
            for (int k = 0; k < n; ++k) inf.push_back({uint32_t(k), u(rng)});
            std::vector<float> sorted;
            for (auto& x : inf) sorted.push_back(x.second);
            std::sort(sorted.rbegin(), sorted.rend());
            const anim::VertexWeights w = anim::normalized_weights(inf, 0);
            const float sum = w.weight.x + w.weight.y + w.weight.z + w.weight.w;
            CHECK(std::abs(sum - 1.f) < 1e-6f);
            // The smallest kept weight is not below any dropped one.
            float smallest_kept = 1e30f;
            for (int k = 0; k < 4; ++k)
                if (w.weight[k] > 0)
                    smallest_kept = std::min(smallest_kept, inf[w.joint[k]].second);
            if (n > 4) CHECK(smallest_kept >= sorted[4]);
        }
    }
}

TEST_CASE("make_chain_rig: weights sum to 1 and use only adjacent joints", "[anim][skinning]") {
    std::vector<std::pair<std::string, TriangleMesh>> meshes;
    meshes.emplace_back("plane 4 x 1", make_plane(4.f, 1.f, 64, 16));
    meshes.emplace_back("sphere", off_centre_sphere(3));
    meshes.emplace_back("torus", make_torus(1.f, 0.3f, 32, 16));
    for (const auto& [name, mesh] : meshes)
        for (int bones : {1, 2, 5, 17}) {
            INFO(name << ", " << bones << " bones");
            anim::ChainRigParams p;
            p.bones = bones;
            const anim::Skin skin = anim::make_chain_rig(mesh, p);
            REQUIRE(skin.joints.size() == size_t(bones));
            REQUIRE(skin.weights.size() == mesh.vertex_count());
            size_t bad_sum = 0, bad_joints = 0;
            std::set<uint32_t> used;
            for (const anim::VertexWeights& w : skin.weights) {
                const float sum = w.weight.x + w.weight.y + w.weight.z + w.weight.w;
                bad_sum += std::abs(sum - 1.f) > 1e-6f;
                uint32_t lo = ~0u, hi = 0;
                for (int k = 0; k < 4; ++k) {
                    if (w.weight[k] < 0.f) ++bad_joints;
                    if (w.weight[k] == 0.f) continue;
                    lo = std::min(lo, w.joint[k]);
                    hi = std::max(hi, w.joint[k]);
                    used.insert(w.joint[k]);
                }
                bad_joints += hi >= uint32_t(bones) || hi - lo > 1;
            }
            CHECK(bad_sum == 0);
            CHECK(bad_joints == 0);
            // Every joint carries some vertex.
            CHECK(used.size() == size_t(bones));
        }
}

TEST_CASE("chain rig pose at a key time composes the keyed rotations along the chain",
          "[anim][skinning]") {
    const TriangleMesh mesh = make_plane(4.f, 1.f, 48, 12);  // extents (4, 1, 0): chain along x
    for (int bend_axis : {-1, 2}) {
        anim::ChainRigParams p;
        p.bones = 5;
        p.amplitude = 0.4f;
        p.frequency = 0.5f;
        p.bend_axis = bend_axis;
        INFO("bend_axis " << bend_axis);
        const anim::Skin skin = anim::make_chain_rig(mesh, p);
        const auto d = make_chain(mesh, p);
        const anim::RestInfo info = anim::measure_rest(mesh.rest);
        // Independently: the chain starts at the rest box's min x, centred in y and z, and steps
        // extent / bones along x; the hinge is perpendicular to the chain and the bend axis.
        const glm::vec3 e_a(1, 0, 0);
        const glm::vec3 e_b = bend_axis < 0 ? glm::vec3(0, 1, 0) : glm::vec3(0, 0, 1);
        const glm::vec3 hinge = glm::cross(e_a, e_b);
        const glm::vec3 start(info.min.x, info.center().y, info.center().z);
        const float step = info.extent().x / float(p.bones);
        const float period = 1.f / p.frequency;
        for (int key : {0, 1, 7, 16, 23, 31}) {
            const float t = period * float(key) / 32.f;
            INFO("key " << key << " t " << t);
            std::vector<glm::mat4> expected;
            glm::mat4 global(1);
            for (int k = 0; k < p.bones; ++k) {
                const double angle =
                    double(p.amplitude) *
                    std::sin(kTauD * (double(t) / double(period) - double(k) / p.bones));
                glm::mat4 offset(1);
                offset[3] = glm::vec4(k == 0 ? start : step * e_a, 1.f);
                global = global * offset * glm::mat4_cast(glm::angleAxis(float(angle), hinge));
                glm::mat4 unbind(1);
                unbind[3] = glm::vec4(-(start + float(k) * step * e_a), 1.f);
                expected.push_back(global * unbind);
            }
            const std::vector<glm::mat4> m = anim::pose(skin, skin.clips[0], t);
            REQUIRE(m.size() == expected.size());
            for (size_t k = 0; k < m.size(); ++k) {
                INFO("joint " << k);
                CHECK(max_error(m[k], expected[k]) < 1e-5f);
            }
            // The deformer at sequence time t (one loop, so clip time t) blends those matrices.
            const Points out = run(*d, mesh.rest, info, t);
            Points blended;
            for (size_t i = 0; i < mesh.vertex_count(); ++i) {
                const anim::VertexWeights& w = skin.weights[i];
                glm::vec3 q(0);
                for (int k = 0; k < 4; ++k)
                    q += w.weight[k] * glm::vec3(expected[w.joint[k]] * glm::vec4(mesh.rest[i], 1));
                blended.push_back(q);
            }
            CHECK(max_error(out, blended) < 1e-5f);
            // One period later the loop repeats.
            CHECK(max_error(run(*d, mesh.rest, info, t + period), out) < 1e-5f);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// 4. Keyframes and playback

TEST_CASE("keyframe playback hits keys exactly and averages at midpoints", "[anim][keyframes]") {
    const size_t n = 5000;  // more than one parallel chunk
    std::vector<Points> shapes{random_points(n, 1, glm::vec3(-1), glm::vec3(1)),
                               random_points(n, 2, glm::vec3(-1), glm::vec3(1)),
                               random_points(n, 3, glm::vec3(-2), glm::vec3(2))};
    auto track = std::make_shared<anim::KeyframeTrack>();
    track->times = {0.f, 1.f, 3.f};
    track->shapes = shapes;
    const anim::RestInfo info{};
    for (bool loop : {true, false}) {
        INFO("loop " << loop);
        anim::Playback pb;
        pb.loop = loop;
        const auto d = anim::make_keyframes(track, pb);
        const Points scratch(n, glm::vec3(7.f));
        CHECK(bit_differences(run(*d, scratch, info, 0.f), shapes[0]) == 0);
        CHECK(bit_differences(run(*d, scratch, info, 1.f), shapes[1]) == 0);
        Points mid01, mid12;
        for (size_t i = 0; i < n; ++i) {
            mid01.push_back(0.5f * (shapes[0][i] + shapes[1][i]));
            mid12.push_back(0.5f * (shapes[1][i] + shapes[2][i]));
        }
        CHECK(max_error(run(*d, scratch, info, 0.5f), mid01) < 1e-6f);
        CHECK(max_error(run(*d, scratch, info, 2.f), mid12) < 1e-6f);
        if (loop) {
            // The track's end is its start again; one duration later everything repeats.
            CHECK(bit_differences(run(*d, scratch, info, 3.f), shapes[0]) == 0);
            CHECK(bit_differences(run(*d, scratch, info, 4.f), shapes[1]) == 0);
            CHECK(max_error(run(*d, scratch, info, 5.f), mid12) < 1e-6f);
        } else {
            CHECK(bit_differences(run(*d, scratch, info, 3.f), shapes[2]) == 0);
            CHECK(bit_differences(run(*d, scratch, info, 10.f), shapes[2]) == 0);
            CHECK(bit_differences(run(*d, scratch, info, -1.f), shapes[0]) == 0);
        }
    }
}

TEST_CASE("Playback::clip_time wraps with loop and clamps without", "[anim][keyframes]") {
    anim::Playback p;
    p.start = 1.f;
    p.end = 3.f;
    p.rate = 2.f;
    p.loop = true;
    // clip = 1 + 2 t, wrapped into [1, 3).
    CHECK(p.clip_time(0.f, 10.f) == 1.f);
    CHECK(p.clip_time(0.5f, 10.f) == 2.f);
    CHECK(p.clip_time(1.f, 10.f) == 1.f);
    CHECK(p.clip_time(1.25f, 10.f) == 1.5f);
    CHECK(p.clip_time(2.75f, 10.f) == 2.5f);
    CHECK(p.clip_time(-0.25f, 10.f) == 2.5f);
    for (float t = -3.f; t < 5.f; t += 0.0625f) {
        const float c = p.clip_time(t, 10.f);
        INFO("t " << t);
        CHECK(c >= 1.f);
        CHECK(c < 3.f);
    }
    p.loop = false;
    CHECK(p.clip_time(0.f, 10.f) == 1.f);
    CHECK(p.clip_time(0.5f, 10.f) == 2.f);
    CHECK(p.clip_time(1.f, 10.f) == 3.f);
    CHECK(p.clip_time(7.f, 10.f) == 3.f);
    CHECK(p.clip_time(-2.f, 10.f) == 1.f);
    // The end is capped by the clip's own duration; a negative end means the clip's end.
    CHECK(p.clip_time(7.f, 2.5f) == 2.5f);
    p.end = -1.f;
    CHECK(p.clip_time(7.f, 4.f) == 4.f);
    p.loop = true;
    CHECK(p.clip_time(2.f, 4.f) == 2.f);  // 1 + 4 = 5, wrapped into [1, 4) is 2
    // An empty span holds the start.
    CHECK(p.clip_time(3.f, 0.5f) == 1.f);
    // Defaults: clip time is sequence time, wrapped into the clip.
    const anim::Playback d;
    CHECK(d.clip_time(0.75f, 2.f) == 0.75f);
    CHECK(d.clip_time(2.75f, 2.f) == 0.75f);
}

// ---------------------------------------------------------------------------------------------
// 5. Explode, directly

namespace {

struct ExplodeCheck {
    size_t pairs = 0, joined = 0;  // adjacent pairs, and those with a shared corner still shared
    size_t bad_edges = 0, bad_paths = 0;
    float min_speed_ratio = 1e9f, max_speed_ratio = 0.f;
};

// `welded` is the source mesh; `moved` are the positions of anim::unweld(welded) after explode
// at time t.
ExplodeCheck check_explosion(const TriangleMesh& welded, const Points& moved,
                             const anim::ExplodeParams& p, float t) {
    ExplodeCheck out;
    const Points rest = anim::unweld(welded).rest;
    auto corner = [&](const Points& pts, uint32_t f, uint32_t welded_vertex) {
        for (int k = 0; k < 3; ++k)
            if (welded.indices[f][k] == welded_vertex) return pts[3 * f + uint32_t(k)];
        FAIL("vertex not in triangle");
        return glm::vec3(0);
    };
    std::map<std::pair<uint32_t, uint32_t>, std::vector<uint32_t>> edges;
    for (uint32_t f = 0; f < welded.triangle_count(); ++f)
        for (int k = 0; k < 3; ++k) {
            const uint32_t a = welded.indices[f][k], b = welded.indices[f][(k + 1) % 3];
            edges[{std::min(a, b), std::max(a, b)}].push_back(f);
        }
    for (const auto& [e, faces] : edges) {
        if (faces.size() != 2) continue;
        ++out.pairs;
        bool joined = false;
        for (uint32_t v : {e.first, e.second})
            joined |= corner(moved, faces[0], v) == corner(moved, faces[1], v);
        out.joined += joined;
    }
    const float tau = std::max(0.f, t - p.start);
    for (uint32_t f = 0; f < welded.triangle_count(); ++f) {
        const glm::vec3 a0 = rest[3 * f], b0 = rest[3 * f + 1], c0 = rest[3 * f + 2];
        const glm::vec3 a1 = moved[3 * f], b1 = moved[3 * f + 1], c1 = moved[3 * f + 2];
        bool edges_kept = std::abs(glm::distance(a0, b0) - glm::distance(a1, b1)) < 1e-4f &&
                          std::abs(glm::distance(b0, c0) - glm::distance(b1, c1)) < 1e-4f &&
                          std::abs(glm::distance(c0, a0) - glm::distance(c1, a1)) < 1e-4f;
        out.bad_edges += !edges_kept;
        const glm::vec3 n = glm::normalize(glm::cross(b0 - a0, c0 - a0));
        glm::vec3 d = (a1 + b1 + c1) / 3.f - (a0 + b0 + c0) / 3.f;
        d.y += 0.5f * p.gravity * tau * tau;  // undo the fall
        const float along = glm::dot(d, n);
        const float across = glm::length(d - along * n);
        const float lo = 0.5f * p.speed * tau, hi = 1.5f * p.speed * tau;
        out.bad_paths += !(along >= lo - 1e-4f && along <= hi + 1e-4f && across < 1e-4f);
        if (tau > 0.f && p.speed > 0.f) {
            out.min_speed_ratio = std::min(out.min_speed_ratio, along / (p.speed * tau));
            out.max_speed_ratio = std::max(out.max_speed_ratio, along / (p.speed * tau));
        }
    }
    return out;
}

}  // namespace

TEST_CASE("explode separates rigid triangles along their normals (unweld + make_explode)",
          "[anim][explode]") {
    const TriangleMesh welded = make_icosphere(2);
    const TriangleMesh loose = anim::unweld(welded);
    REQUIRE(loose.triangle_count() == welded.triangle_count());
    REQUIRE(loose.vertex_count() == 3 * welded.triangle_count());
    bool unweld_ok = true;
    for (uint32_t f = 0; f < loose.triangle_count(); ++f)
        for (int k = 0; k < 3; ++k) {
            unweld_ok &= loose.indices[f][k] == 3 * f + uint32_t(k);
            unweld_ok &= loose.rest[3 * f + uint32_t(k)] == welded.rest[welded.indices[f][k]];
        }
    CHECK(unweld_ok);
    CHECK(loose.current == loose.rest);

    anim::ExplodeParams p;
    p.speed = 0.6f;
    p.spin = 2.5f;
    p.start = 0.2f;
    p.gravity = 0.8f;
    p.seed = 3;
    const auto d = anim::make_explode(p, loose);
    const anim::RestInfo info = anim::measure_rest(loose.rest);
    for (float t : {0.f, 0.1f, 0.2f}) {
        INFO("t = " << t << " (before the start)");
        CHECK(bit_differences(run(*d, loose.rest, info, t), loose.rest) == 0);
    }
    for (float t : {0.3f, 0.7f, 1.6f}) {
        INFO("t = " << t);
        const ExplodeCheck c = check_explosion(welded, run(*d, loose.rest, info, t), p, t);
        CHECK(c.pairs == 480);  // every edge of the icosphere is shared by two triangles
        CHECK(c.joined == 0);
        CHECK(c.bad_edges == 0);
        CHECK(c.bad_paths == 0);
        // The per-triangle speed really is varied over 0.5..1.5.
        CHECK(c.min_speed_ratio < 0.7f);
        CHECK(c.max_speed_ratio > 1.3f);
    }
    SECTION("spin alone keeps centroids, gravity alone drops them by g tau^2 / 2") {
        anim::ExplodeParams q = p;
        q.speed = 0.f;
        q.gravity = 0.f;
        const ExplodeCheck spin = check_explosion(
            welded, run(*anim::make_explode(q, loose), loose.rest, info, 1.f), q, 1.f);
        CHECK(spin.bad_edges == 0);
        CHECK(spin.bad_paths == 0);
        CHECK(spin.joined == 0);
        q.spin = 0.f;
        q.gravity = 2.f;
        const Points fallen = run(*anim::make_explode(q, loose), loose.rest, info, 1.2f);
        Points expected = loose.rest;
        for (auto& v : expected) v.y -= 0.5f * 2.f * 1.f * 1.f;
        CHECK(max_error(fallen, expected) < 1e-5f);
    }
    SECTION("a different seed moves triangles differently, the same seed identically") {
        anim::ExplodeParams q = p;
        q.seed = 4;
        const Points a = run(*d, loose.rest, info, 1.f);
        CHECK(bit_differences(run(*anim::make_explode(p, loose), loose.rest, info, 1.f), a) == 0);
        CHECK(bit_differences(run(*anim::make_explode(q, loose), loose.rest, info, 1.f), a) > 0);
    }
}

// ---------------------------------------------------------------------------------------------
// 7. Refit stays exact under every deformer

namespace {

std::vector<Named> every_deformer(const TriangleMesh& mesh, const TriangleMesh& loose) {
    std::vector<Named> out;
    out.push_back({"wave", [] { return anim::make_wave({0.08f, 0.4f, 1.f, 0, 1}); }});
    out.push_back({"twist", [] { return anim::make_twist({1.5f, 0.5f, 1}); }});
    out.push_back({"bend", [] { return anim::make_bend({2.f, 0.5f, 1, 0}); }});
    out.push_back({"taper", [] { return anim::make_taper({0.8f, 0.5f, 1}); }});
    out.push_back({"pulse", [] { return anim::make_pulse({0.3f, 1.f}); }});
    out.push_back({"noise", [] { return anim::make_noise({0.05f, 3.f, 1.f}); }});
    out.push_back({"explode", [&loose] {
                       anim::ExplodeParams p;
                       p.start = 0.05f;
                       p.gravity = 0.5f;
                       return anim::make_explode(p, loose);
                   }});
    out.push_back({"chain", [&mesh] {
                       anim::ChainRigParams p;
                       p.bones = 5;
                       p.amplitude = 0.5f;
                       return make_chain(mesh, p);
                   }});
    out.push_back({"morph", [&mesh] { return make_morph(morph_shapes(mesh.rest), 0.25f); }});
    return out;
}

}  // namespace

TEST_CASE("refit stays bit-exact under every deformer over several frames", "[anim][refit]") {
    std::vector<std::pair<std::string, TriangleMesh>> meshes;
    meshes.emplace_back("icosphere 3", off_centre_sphere(3));
    meshes.emplace_back("torus", make_torus(1.f, 0.3f, 48, 24));
    for (const auto& [mesh_name, welded] : meshes) {
        const TriangleMesh loose = anim::unweld(welded);
        for (const Named& nd : every_deformer(welded, loose)) {
            TriangleMesh mesh = nd.name == "explode" ? loose : welded;
            const anim::RestInfo info = anim::measure_rest(mesh.rest);
            const auto d = nd.make();
            for (const BuildOptions& opt : drtest::option_sets({1, 4})) {
                INFO(mesh_name << ", " << nd.name << ", " << drtest::name_of(opt));
                mesh.current = run(*d, mesh.rest, info, 0.f);
                Bvh bvh = build_bvh(mesh, opt);
                size_t moved = 0;
                for (int f = 1; f <= 6; ++f) {
                    const float t = 0.13f * float(f);
                    INFO("frame " << f << " t " << t);
                    mesh.current = run(*d, mesh.rest, info, t);
                    moved += bit_differences(mesh.current, mesh.rest);
                    refit(bvh, mesh);
                    size_t inexact = 0;
                    for (uint32_t i = 0; i < bvh.nodes.size(); ++i)
                        inexact += !drtest::same_bits(bvh.nodes[i].box(),
                                                      drtest::subtree_box(bvh, mesh, i));
                    CHECK(inexact == 0);
                    CHECK(drtest::same_bits(bvh.bounds(), build_bvh(mesh, opt).bounds()));
                    const std::vector<std::string> problems = validate(bvh, triangle_boxes(mesh));
                    INFO((problems.empty() ? std::string() : problems.front()));
                    CHECK(problems.empty());
                }
                // The deformation really moved the mesh, or the test proves nothing.
                CHECK(moved > 0);
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// 8. Determinism

TEST_CASE("deformers are pure functions of t: history and thread count do not matter",
          "[anim][determinism]") {
    const TriangleMesh welded = off_centre_sphere(5);  // 10242 vertices: several parallel chunks
    const TriangleMesh loose = anim::unweld(make_icosphere(4));  // 5120 triangles
    std::vector<Named> all = every_deformer(welded, loose);
    all.push_back({"skinning (explicit skin)", [&welded] {
                       auto skin = identity_skin(welded.vertex_count(), true);
                       skin->clips[0].channels[1].rotations[1] =
                           glm::angleAxis(0.7f, glm::vec3(0, 0, 1));
                       return anim::make_skinning(skin, 0, anim::Playback{}, welded.rest);
                   }});
    for (const Named& nd : all) {
        const TriangleMesh& mesh = nd.name == "explode" ? loose : welded;
        const anim::RestInfo info = anim::measure_rest(mesh.rest);
        INFO(nd.name);
        const Points fresh = run(*nd.make(), mesh.rest, info, 0.7f);
        CHECK(bit_differences(fresh, mesh.rest) > 0);
        // The same object after evaluating other times first, into a reused buffer.
        const auto d = nd.make();
        Points buffer = mesh.rest;
        for (float t = 0.1f; t < 0.65f; t += 0.1f) {
            std::copy(mesh.rest.begin(), mesh.rest.end(), buffer.begin());
            d->apply(buffer, info, t);
        }
        std::copy(mesh.rest.begin(), mesh.rest.end(), buffer.begin());
        d->apply(buffer, info, 0.7f);
        CHECK(bit_differences(buffer, fresh) == 0);
        // Backwards in time too.
        CHECK(bit_differences(run(*d, mesh.rest, info, 0.7f), fresh) == 0);
        for (size_t threads : {size_t(1), size_t(3), size_t(8)}) {
            INFO(threads << " threads");
            tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
            CHECK(bit_differences(run(*nd.make(), mesh.rest, info, 0.7f), fresh) == 0);
        }
    }
    SECTION("a composed list, evaluated in shuffled frame order") {
        anim::DeformerList list;
        anim::ChainRigParams cp;
        cp.amplitude = 0.3f;
        list.push_back(make_chain(welded, cp));
        list.push_back(anim::make_twist({1.f, 0.5f, 1}));
        list.push_back(anim::make_noise({0.02f, 4.f, 1.f}));
        list.push_back(anim::make_wave({0.05f, 0.5f, 1.f, 0, 1}));
        const anim::RestInfo info = anim::measure_rest(welded.rest);
        std::vector<Points> in_order;
        for (int f = 0; f < 8; ++f) in_order.push_back(run_list(list, welded.rest, info, f / 24.f));
        for (int f : {5, 2, 7, 0, 3, 3, 6, 1, 4}) {
            INFO("frame " << f);
            CHECK(bit_differences(run_list(list, welded.rest, info, f / 24.f),
                                  in_order[size_t(f)]) == 0);
        }
        tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 1);
        CHECK(bit_differences(run_list(list, welded.rest, info, 5 / 24.f), in_order[5]) == 0);
    }
}
