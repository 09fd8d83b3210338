// The auto rebuild policy: TreeCost's bookkeeping (baseline, lost time, reset on build), the
// rule's threshold and its union with other rules, and the policy driving real trees through the
// animation loop (update_scene, render_frame, record_render_cost, as run_frames does): an
// exploding mesh is rebuilt, a mesh that never changes is not.
#include <catch2/catch.hpp>
#include <cmath>

#include "base/stopwatch.h"
#include "io/sequence.h"
#include "policy/policy.h"
#include "render/render.h"
#include "scene/frame_update.h"
#include "test_support.h"

using namespace dr;
using namespace drtest;

namespace {

TreeHistory with_cost(double build_ms, double lost_ms, uint32_t since = 1) {
    TreeHistory h;
    h.frames_since_build = since;
    h.cost.build_ms = build_ms;
    h.cost.baseline_work = 10;
    h.cost.lost_ms = lost_ms;
    return h;
}

// A sequence file: width x height (48x36 by default), one sun, the given [[meshes]] /
// [[instances]] tables.
std::string small_sequence(int count, const std::string& meshes, int width = 48, int height = 36) {
    return "frames = { count = " + std::to_string(count) +
           ", fps = 24 }\n"
           "output = { pattern = \"out/f.####.png\", width = " +
           std::to_string(width) + ", height = " + std::to_string(height) +
           ", samples = 1 }\n"
           "camera = { fov = 50, from = [0, 0.8, 4], at = [0, 0, 0] }\n"
           "bvh = { builder = \"sah\", leaf_size = 2, policy = \"auto\" }\n"
           "[[lights]]\n"
           "type = \"direct\"\n"
           "direction = [1, 2, 1]\n" +
           meshes +
           "[[meshes]]\n"
           "name = \"ground\"\n"
           "box = [6, 0.1, 6]\n"
           "[[instances]]\n"
           "mesh = \"ground\"\n"
           "translate = [0, -1.2, 0]\n";
}

const MeshObject& mesh_named(const Scene& s, const std::string& name) {
    for (const MeshObject& m : s.meshes)
        if (m.name == name) return m;
    FAIL("no mesh " << name);
    return s.meshes.front();
}

struct FrameResult {
    int frame;
    TreeFrameStats trees;
    double render_ms, work_per_ray;
};

// One frame the way app::run_frames does it: update the trees under the policy, render, then
// hand the measured render time and work per ray to the auto policy's bookkeeping.
FrameResult step(Sequence& seq, const RebuildPolicy& policy, int frame) {
    const SequenceSettings& s = seq.settings;
    FrameResult r{frame, {}, 0, 0};
    r.trees = update_scene(seq.scene, frame, s.time_of(frame), policy, s.build);
    RenderCounters counters;
    const RenderSettings rs{s.width, s.height, s.samples, uint32_t(frame)};
    Stopwatch clock;
    render_frame(seq.scene, rs, counters);
    r.render_ms = clock.ms();
    r.work_per_ray = double(counters.work()) / double(std::max<uint64_t>(counters.rays(), 1));
    record_render_cost(seq.scene, r.render_ms, r.work_per_ray);
    return r;
}

}  // namespace

TEST_CASE("TreeCost: baseline after a build, lost time from extra work, reset on build",
          "[policy][auto]") {
    TreeCost c;
    c.on_build(3.5);
    CHECK(c.build_ms == 3.5);
    CHECK(c.baseline_work < 0);
    CHECK(c.lost_ms == 0);

    SECTION("the first render after a build sets the baseline and adds nothing") {
        c.on_render(40, 12);
        CHECK(c.baseline_work == 12);
        CHECK(c.lost_ms == 0);
        CHECK(c.build_ms == 3.5);
    }
    SECTION("equal work adds nothing however slow the frame") {
        c.on_render(1, 12);
        for (double ms : {1.0, 50.0, 1e6}) c.on_render(ms, 12);
        CHECK(c.lost_ms == 0);
        CHECK(c.baseline_work == 12);
    }
    SECTION("less work than the baseline adds nothing") {
        c.on_render(1, 12);
        c.on_render(30, 6);
        CHECK(c.lost_ms == 0);
        CHECK(c.baseline_work == 12);  // the baseline stays the frame after the build
    }
    SECTION("work doubling adds half the render time, and frames add up") {
        c.on_render(5, 12);
        c.on_render(10, 24);
        CHECK(c.lost_ms == Approx(5));
        c.on_render(8, 48);  // four times the work: 3/4 of the frame was lost
        CHECK(c.lost_ms == Approx(5 + 6));
        c.on_render(4, 24);
        CHECK(c.lost_ms == Approx(5 + 6 + 2));
    }
    SECTION("on_build resets everything but the new build time") {
        c.on_render(5, 12);
        c.on_render(10, 24);
        REQUIRE(c.lost_ms > 0);
        c.on_build(0.25);
        CHECK(c.build_ms == 0.25);
        CHECK(c.baseline_work < 0);
        CHECK(c.lost_ms == 0);
        // And the next render is a baseline again, whatever its work.
        c.on_render(100, 1000);
        CHECK(c.baseline_work == 1000);
        CHECK(c.lost_ms == 0);
    }
}

TEST_CASE("the auto rule fires exactly when lost time exceeds the build time", "[policy][auto]") {
    const RebuildPolicy a = RebuildPolicy::parse("auto");
    REQUIRE(a.rules().size() == 1);
    CHECK(a.rules()[0].kind == PolicyRule::Kind::cost);
    CHECK_FALSE(a.measures_tree());

    SECTION("strictly greater than the build time") {
        CHECK_FALSE(a.rebuild_before_refit(with_cost(2, 0)));
        CHECK_FALSE(a.rebuild_before_refit(with_cost(2, 1.999)));
        CHECK_FALSE(a.rebuild_before_refit(with_cost(2, 2)));
        CHECK(a.rebuild_before_refit(with_cost(2, 2.000001)));
        CHECK(a.rebuild_before_refit(with_cost(2, 50)));
        CHECK_FALSE(a.rebuild_before_refit(TreeHistory{}));  // nothing measured yet
        CHECK(a.rebuild_before_refit(with_cost(0, 1e-9)));
    }
    SECTION("frames and tree metrics do not matter to it") {
        for (uint32_t since : {1u, 5u, 1000u}) {
            TreeHistory h = with_cost(2, 1, since);
            h.volume_ratio = 100;
            h.sah_ratio = 100;
            INFO("since " << since);
            CHECK_FALSE(a.rebuild_before_refit(h));
            CHECK_FALSE(a.rebuild_after_refit(h));
            h.cost.lost_ms = 3;
            CHECK(a.rebuild_before_refit(h));
            CHECK_FALSE(a.rebuild_after_refit(h));
        }
    }
    SECTION("auto+every:5 fires on the union") {
        const RebuildPolicy both = RebuildPolicy::parse("auto+every:5");
        const RebuildPolicy every = RebuildPolicy::parse("every:5");
        REQUIRE(both.rules().size() == 2);
        CHECK_FALSE(both.measures_tree());
        for (uint32_t since : {1u, 4u, 5u, 6u, 40u})
            for (double lost : {0.0, 1.0, 2.0, 2.5, 9.0}) {
                const TreeHistory h = with_cost(2, lost, since);
                INFO("since " << since << " lost " << lost);
                const bool expect = since >= 5 || lost > 2;
                CHECK(both.rebuild_before_refit(h) == expect);
                CHECK(both.rebuild_before_refit(h) ==
                      (a.rebuild_before_refit(h) || every.rebuild_before_refit(h)));
                CHECK_FALSE(both.rebuild_after_refit(h));
            }
    }
}

TEST_CASE("auto rebuilds an exploding mesh and leaves a mesh without deformers alone",
          "[policy][auto][scene]") {
    // Whether auto rebuilds at all rests on measured times: the render time lost must outgrow
    // the time of a build. At 48x36 pixels the first rebuild came after five frames with 20%
    // to spare, and under AddressSanitizer (builds slowed more than renders) sometimes never.
    // 192x144 traces 16 times the rays over the same 1280 triangles, so the loss passes the
    // build time within a frame or two (measured: one frame, under ASan too).
    TempDir d;
    const std::string path = d.write(
        "explode.toml",
        small_sequence(24,
                       "[[meshes]]\n"
                       "name = \"bomb\"\n"
                       "icosphere = { level = 3, radius = 0.7 }\n"
                       "deform = [{ type = \"explode\", speed = 2.5, spin = 8, seed = 3 }]\n",
                       192, 144));
    Sequence seq = load_sequence(path);
    const RebuildPolicy policy = RebuildPolicy::parse("auto");
    const int first = 2, last = 21;
    const MeshObject& bomb = mesh_named(seq.scene, "bomb");
    const MeshObject& ground = mesh_named(seq.scene, "ground");
    REQUIRE(bomb.animated());
    REQUIRE_FALSE(ground.animated());

    int later_builds = 0;
    double first_work = 0, most_work = 0;
    for (int f = first; f <= last; ++f) {
        INFO("frame " << f);
        const TreeCost before = bomb.cost;
        INFO("before: build " << before.build_ms << " ms, lost " << before.lost_ms
                              << " ms, baseline work " << before.baseline_work);
        const FrameResult r = step(seq, policy, f);
        if (f == first) {
            CHECK(bomb.built_frame == first);
            first_work = r.work_per_ray;
        } else {
            // The rule as the tree saw it before this frame: rebuilt exactly when the time lost
            // since the last build exceeded that build's time.
            const bool rebuilt = bomb.built_frame == f;
            CHECK(rebuilt == (before.lost_ms > before.build_ms));
            if (rebuilt) {
                ++later_builds;
                CHECK(r.trees.rebuilds > 0);
                // This frame's render was the new tree's baseline.
                CHECK(bomb.cost.baseline_work == r.work_per_ray);
                CHECK(bomb.cost.lost_ms == 0);
            }
        }
        most_work = std::max(most_work, r.work_per_ray);
        CHECK(ground.built_frame == first);  // no deformers: never rebuilt
    }
    INFO("work per ray: first frame " << first_work << ", most " << most_work);
    // Refit of an exploding mesh balloons its boxes: the traversal work must have grown.
    CHECK(most_work > 1.5 * first_work);
    CHECK(later_builds > 0);
    CHECK(bomb.built_frame > first);
}

TEST_CASE("auto never rebuilds a mesh that does not move", "[policy][auto][scene]") {
    TempDir d;
    const std::string path =
        d.write("still.toml",
                small_sequence(30,
                               "[[meshes]]\n"
                               "name = \"still\"\n"
                               "icosphere = { level = 3, radius = 0.7 }\n"
                               "deform = [{ type = \"wave\", amplitude = 0, wavelength = 0.4, "
                               "speed = 2 }]\n"));
    Sequence seq = load_sequence(path);
    const RebuildPolicy policy = RebuildPolicy::parse("auto");
    const MeshObject& still = mesh_named(seq.scene, "still");
    const MeshObject& ground = mesh_named(seq.scene, "ground");
    REQUIRE(still.animated());  // animated, but the deformer is the identity
    const int first = 5, last = 24;
    double first_work = -1;
    for (int f = first; f <= last; ++f) {
        INFO("frame " << f);
        const FrameResult r = step(seq, policy, f);
        if (f == first) {
            first_work = r.work_per_ray;
            CHECK(r.trees.rebuilds == 3);  // two meshes and the top tree
            continue;
        }
        // The same tree over the same triangles: the same traversal, so nothing is lost.
        CHECK(r.work_per_ray == first_work);
        CHECK(r.trees.rebuilds == 0);
        CHECK(still.built_frame == first);
        CHECK(ground.built_frame == first);
        CHECK(seq.scene.top_built_frame == first);
        CHECK(still.cost.lost_ms == 0);
        CHECK(still.cost.baseline_work == first_work);
        CHECK(seq.scene.top_cost.lost_ms == 0);
    }
}

TEST_CASE("auto does not rebuild a still mesh because another mesh degrades the frame",
          "[policy][auto][scene]") {
    // Each tree follows the policy on its own: record_render_cost charges the scene's work per
    // ray only to trees whose boxes changed since their build, so the still
    // mesh's tree, which never changes, is not rebuilt when the exploding one slows the frame.
    TempDir d;
    const std::string path = d.write(
        "both.toml",
        small_sequence(24,
                       "[[meshes]]\n"
                       "name = \"bomb\"\n"
                       "icosphere = { level = 3, radius = 0.5 }\n"
                       "deform = [{ type = \"explode\", speed = 2.5, spin = 8, seed = 3 }]\n"
                       "[[instances]]\n"
                       "mesh = \"bomb\"\n"
                       "translate = [-0.7, 0, 0]\n"
                       "[[meshes]]\n"
                       "name = \"still\"\n"
                       "icosphere = { level = 3, radius = 0.5 }\n"
                       "deform = [{ type = \"wave\", amplitude = 0 }]\n"
                       "[[instances]]\n"
                       "mesh = \"still\"\n"
                       "translate = [0.7, 0, 0]\n"));
    Sequence seq = load_sequence(path);
    const RebuildPolicy policy = RebuildPolicy::parse("auto");
    const MeshObject& bomb = mesh_named(seq.scene, "bomb");
    const MeshObject& still = mesh_named(seq.scene, "still");
    int still_builds = 0;
    for (int f = 0; f < 20; ++f) {
        step(seq, policy, f);
        still_builds += f > 0 && still.built_frame == f;
    }
    INFO("the exploding mesh was last built at frame " << bomb.built_frame);
    CHECK(still_builds == 0);
    CHECK(still.built_frame == 0);
}
