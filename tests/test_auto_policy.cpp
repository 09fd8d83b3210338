// The auto rebuild policy: TreeCost's bookkeeping (baseline, lost time as the growth of the
// tree's share of the frame's work, reset on build), the rule's threshold and its union with
// other rules, the work counted inside each mesh's tree, and the policy driving real trees
// through the animation loop (update_scene, render_frame, record_render_cost, as run_frames
// does): an exploding mesh is rebuilt, a mesh that never changes is not, and a frame's loss is
// charged once however many trees degrade.
#include <catch2/catch.hpp>
#include <cmath>
#include <functional>
#include <random>

#include "base/stopwatch.h"
#include "bvh/subtree_rebuild.h"
#include "io/sequence.h"
#include "policy/policy.h"
#include "render/render.h"
#include "scene/frame_update.h"
#include "scene/trace.h"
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
// [[instances]] tables, and a ground box under them unless `ground` is false.
std::string small_sequence(int count, const std::string& meshes, int width = 48, int height = 36,
                           bool ground = true) {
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
           (ground ? "[[meshes]]\n"
                     "name = \"ground\"\n"
                     "box = [6, 0.1, 6]\n"
                     "[[instances]]\n"
                     "mesh = \"ground\"\n"
                     "translate = [0, -1.2, 0]\n"
                   : "");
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
    RenderCounters counters;
    // Tests per ray inside the tree of mesh `m`.
    double work_in(size_t m) const {
        return double(counters.mesh_work.at(m)) / double(std::max<uint64_t>(counters.rays(), 1));
    }
};

// One frame the way app::run_frames does it: update the trees under the policy, render, then
// hand the measured render time and work per ray to the auto policy's bookkeeping.
FrameResult step(Sequence& seq, const RebuildPolicy& policy, int frame) {
    const SequenceSettings& s = seq.settings;
    FrameResult r{frame, {}, 0, 0, {}};
    r.trees = update_scene(seq.scene, frame, s.time_of(frame), policy, s.build);
    const RenderSettings rs{s.width, s.height, s.samples, uint32_t(frame)};
    Stopwatch clock;
    render_frame(seq.scene, rs, r.counters);
    r.render_ms = clock.ms();
    r.work_per_ray = double(r.counters.work()) / double(std::max<uint64_t>(r.counters.rays(), 1));
    record_render_cost(seq.scene, r.render_ms, r.counters.frame_work());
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
        c.on_render(40, 12, 12);
        CHECK(c.baseline_work == 12);
        CHECK(c.lost_ms == 0);
        CHECK(c.build_ms == 3.5);
    }
    SECTION("equal work adds nothing however slow the frame") {
        c.on_render(1, 12, 12);
        for (double ms : {1.0, 50.0, 1e6}) c.on_render(ms, 12, 12);
        CHECK(c.lost_ms == 0);
        CHECK(c.baseline_work == 12);
    }
    SECTION("less work than the baseline adds nothing") {
        c.on_render(1, 12, 12);
        c.on_render(30, 6, 6);
        CHECK(c.lost_ms == 0);
        CHECK(c.baseline_work == 12);  // the baseline stays the frame after the build
    }
    SECTION("work doubling adds half the render time, and frames add up") {
        c.on_render(5, 12, 12);
        c.on_render(10, 24, 24);
        CHECK(c.lost_ms == Approx(5));
        c.on_render(8, 48, 48);  // four times the work: 3/4 of the frame was lost
        CHECK(c.lost_ms == Approx(5 + 6));
        c.on_render(4, 24, 24);
        CHECK(c.lost_ms == Approx(5 + 6 + 2));
    }
    SECTION("a tree doing part of the frame's work is charged the growth of its part") {
        c.on_render(5, 12, 48);
        c.on_render(10, 24, 48);  // 12 more tests of 48 in all: a quarter of the frame
        CHECK(c.lost_ms == Approx(2.5));
        c.on_render(10, 36, 40);
        CHECK(c.lost_ms == Approx(2.5 + 6));
        c.on_render(10, 12, 100);  // back to its baseline: nothing, however the frame grew
        CHECK(c.lost_ms == Approx(2.5 + 6));
    }
    SECTION("a tree whose boxes are as built is charged nothing") {
        c.on_render(5, 12, 12);
        c.degraded = false;
        c.on_render(10, 48, 48);
        CHECK(c.lost_ms == 0);
    }
    SECTION("on_build resets everything but the new build time") {
        c.on_render(5, 12, 12);
        c.on_render(10, 24, 24);
        REQUIRE(c.lost_ms > 0);
        c.on_build(0.25);
        CHECK(c.build_ms == 0.25);
        CHECK(c.baseline_work < 0);
        CHECK(c.lost_ms == 0);
        // And the next render is a baseline again, whatever its work.
        c.on_render(100, 1000, 1000);
        CHECK(c.baseline_work == 1000);
        CHECK(c.lost_ms == 0);
    }
}

TEST_CASE("auto chooses the builder whose measured cost per frame is lower", "[policy][auto]") {
    const RebuildPolicy a = RebuildPolicy::parse("auto");
    TreeHistory h;
    h.learned.sah.on_build(160);
    SECTION("nothing measured of the degradation yet: the sequence's builder") {
        CHECK(a.rebuild_builder(h, SplitStrategy::sah) == SplitStrategy::sah);
    }
    SECTION("a tree that degrades: the fast builder is tried, then its own figures decide") {
        h.learned.degradation = 10;
        CHECK(a.rebuild_builder(h, SplitStrategy::sah) == SplitStrategy::lbvh);
        // sqrt(2 a B): sah 56.6 ms per frame; fast at 40 ms: 28.3 plus its extra render time.
        h.learned.fast.on_build(90);  // a first build, slowed by its memory's first touch
        h.learned.fast.on_build(40);
        REQUIRE(h.learned.fast.trusted());
        CHECK(h.learned.fast.ms == 40);
        h.learned.share_ms = 400;  // 6% more work of 400 ms: 24 ms, still cheaper
        CHECK(a.rebuild_builder(h, SplitStrategy::sah) == SplitStrategy::lbvh);
        h.learned.share_ms = 500;  // 30 ms: dearer
        CHECK(a.rebuild_builder(h, SplitStrategy::sah) == SplitStrategy::sah);
    }
    SECTION("one slow fast build is not trusted; two are") {
        h.learned.degradation = 10;
        h.learned.fast.on_build(170);
        CHECK(a.rebuild_builder(h, SplitStrategy::sah) == SplitStrategy::lbvh);
        h.learned.fast.on_build(175);  // a fast build that is not faster
        CHECK(h.learned.fast.ms == 170);
        CHECK(a.rebuild_builder(h, SplitStrategy::sah) == SplitStrategy::sah);
    }
    SECTION("the degradation so far: the current tree's loss over its frames") {
        h.frames_since_build = 4;
        h.cost.lost_ms = 80;  // a = 2 * 80 / 16 = 10, as above
        CHECK(a.rebuild_builder(h, SplitStrategy::sah) == SplitStrategy::lbvh);
        // auto then rebuilds once the loss exceeds the fast build's expected time.
        CHECK(a.expected_build_ms(h) == 40);
        h.cost.lost_ms = 39;
        CHECK_FALSE(a.rebuild_before_refit(h));
        h.cost.lost_ms = 41;
        CHECK(a.rebuild_before_refit(h));
    }
    SECTION("only auto chooses, and only over a SAH sequence builder") {
        h.learned.degradation = 10;
        CHECK(RebuildPolicy::parse("every:3").rebuild_builder(h, SplitStrategy::sah) ==
              SplitStrategy::sah);
        CHECK(a.rebuild_builder(h, SplitStrategy::midpoint) == SplitStrategy::midpoint);
        CHECK(RebuildPolicy::parse("auto@sah").rebuild_builder(h, SplitStrategy::sah) ==
              SplitStrategy::sah);
    }
}

TEST_CASE("auto repairs a degraded tree while the repair saves more than it costs",
          "[policy][auto]") {
    const RebuildPolicy a = RebuildPolicy::parse("auto");
    struct Repair {
        const char* name;
        RepairRecord AutoRecord::*record;
        std::function<bool(const TreeHistory&)> chosen;
    };
    const Repair repairs[] = {
        {"rotate", &AutoRecord::rotate, [&](const TreeHistory& h) { return a.rotates(h); }},
        {"partial", &AutoRecord::partial,
         [&](const TreeHistory& h) { return a.partial_growth(h) == 1.5; }},
    };
    for (const Repair& r : repairs) {
        INFO(r.name);
        TreeHistory h;
        h.sequence_builder = SplitStrategy::midpoint;  // no fast builds: the SAH record is B
        h.learned.sah.on_build(10);
        h.learned.sah.on_build(10);
        h.learned.share_ms = 30;
        h.cost.degraded = true;
        h.frames_since_build = 2;
        RepairRecord& record = h.learned.*r.record;
        h.cost.lost_ms = 4;  // less than half the build: not worth a repair yet
        CHECK_FALSE(r.chosen(h));
        // a = 3: rebuilding costs sqrt(2 a B) = 7.7 ms a frame, and a trial is expected to take
        // a fifth of a build, 2 ms: tried.
        h.cost.lost_ms = 6;
        CHECK(r.chosen(h));
        // The same loss over 12 frames: a = 0.083, and rebuilding costs 1.3 ms a frame, less
        // than the trial would.
        h.frames_since_build = 12;
        CHECK_FALSE(r.chosen(h));
        h.frames_since_build = 2;
        record.on_use(2, 1);  // cost 2 ms, saved 1 ms a frame
        CHECK_FALSE(r.chosen(h));
        // Retried once enough builds have passed since it was measured, if it could pay at all.
        for (uint32_t b = 1; b < RepairRecord::kRetryBuilds; ++b) {
            ++record.builds_since;
            CHECK_FALSE(r.chosen(h));
        }
        ++record.builds_since;
        h.learned.share_ms = 1.5;  // less than the 2 ms it costs: it cannot pay
        CHECK_FALSE(r.chosen(h));
        h.learned.share_ms = 30;
        CHECK(r.chosen(h));
        record.on_use(2, 2.5);
        CHECK(r.chosen(h));
        h.cost.degraded = false;  // a tree as built needs no repair
        CHECK_FALSE(r.chosen(h));
    }
    CHECK_FALSE(RebuildPolicy::parse("every:4").rotates(TreeHistory{}));
    CHECK(RebuildPolicy::parse("every:4").partial_growth(TreeHistory{}) == 0);
}

TEST_CASE("auto's subtree rebuilds cover a smaller share than a partial rule's", "[policy][auto]") {
    const TreeHistory h;
    CHECK(RebuildPolicy::parse("auto").partial_share(h) < SubtreeQuality{}.max_share);
    CHECK(RebuildPolicy::parse("auto+partial:2").partial_share(h) == SubtreeQuality{}.max_share);
    TreeHistory degraded;
    degraded.cost.degraded = true;
    degraded.cost.lost_ms = 1e9;
    CHECK(RebuildPolicy::parse("auto+partial:2").partial_growth(degraded) == 2);
}

TEST_CASE("auto builds for the frames ahead when that costs least per frame", "[policy][auto]") {
    const RebuildPolicy a = RebuildPolicy::parse("auto");
    TreeHistory h;
    h.sees_ahead = true;
    h.learned.sah.on_build(100);
    h.learned.sah.on_build(100);
    h.learned.fast.on_build(100);  // no faster: the SAH build's sqrt(2 a B) = 44.7 ms a frame
    h.learned.fast.on_build(100);
    h.learned.degradation = 10;
    SECTION("the priors: 3.2 builds for a tree that degrades at 0.4 of the rate, which loses") {
        CHECK(a.auto_rebuild(h).kind == AutoRebuild::Kind::sequence);
        CHECK(a.rebuild_window(h) == 0);
    }
    SECTION("a measured temporal tree that holds: built for the interval it allows") {
        h.learned.temporal.on_build(200);
        h.learned.temporal.on_build(200);
        h.learned.temporal_degradation = 1;  // kept sqrt(2 * 200 / 1) = 20 frames, 20 ms a frame
        const AutoRebuild r = a.auto_rebuild(h);
        CHECK(r.kind == AutoRebuild::Kind::temporal);
        CHECK(r.window == 20);
        CHECK(a.rebuild_window(h) == 20);
        CHECK(a.expected_build_ms(h) == 200);
        CHECK(a.rebuild_builder(h, SplitStrategy::sah) == SplitStrategy::sah);
        // Only a tree that can see its frames ahead, and only under auto without a builder.
        h.sees_ahead = false;
        CHECK(a.rebuild_window(h) == 0);
        h.sees_ahead = true;
        CHECK(RebuildPolicy::parse("auto@sah").rebuild_window(h) == 0);
        CHECK(RebuildPolicy::parse("every:3").rebuild_window(h) == 0);
        CHECK(RebuildPolicy::parse("every:3+temporal:6").rebuild_window(h) == 6);
        // A window stays within its limits however little the tree degrades.
        h.learned.temporal_degradation = 1e-6;
        CHECK(a.auto_rebuild(h).window == 32);
    }
    SECTION("a temporal tree's own loss measures how it degrades, not a tree of one frame") {
        h.learned.temporal.on_build(200);
        h.learned.temporal.on_build(200);
        h.learned.temporal_degradation = 1;
        h.built_ahead = true;
        h.frames_since_build = 4;
        h.cost.lost_ms = 80;  // a = 10, as fast as the last SAH tree: 63 ms a frame
        CHECK(a.auto_rebuild(h).kind == AutoRebuild::Kind::sequence);
        h.cost.lost_ms = 8;  // a = 1: 20 ms a frame
        CHECK(a.auto_rebuild(h).kind == AutoRebuild::Kind::temporal);
        // The same loss on a SAH tree: that tree degrades as slowly, and its build is cheaper.
        h.built_ahead = false;
        CHECK(a.auto_rebuild(h).kind == AutoRebuild::Kind::sequence);
    }
}

TEST_CASE("auto makes no rebuild that the frames left cannot repay", "[policy][auto]") {
    const RebuildPolicy a = RebuildPolicy::parse("auto");
    TreeHistory h;
    h.cost.build_ms = 100;
    h.frames_since_build = 10;
    h.cost.lost_ms = 120;              // past the build's time, lost at 24 ms a frame by now
    CHECK(a.rebuild_before_refit(h));  // the frames left not known
    h.frames_left = 3;                 // four frames to render, this one included: 96 ms
    CHECK_FALSE(a.rebuild_before_refit(h));
    h.frames_left = 4;  // five: 120 ms, more than the build
    CHECK(a.rebuild_before_refit(h));
    h.frames_left = 0;
    CHECK(RebuildPolicy::parse("every:5").rebuild_before_refit(h));  // only auto weighs this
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
    const size_t bomb_id = size_t(&bomb - seq.scene.meshes.data());
    REQUIRE(bomb.animated());
    REQUIRE_FALSE(ground.animated());

    int later_builds = 0;
    double first_work = 0, most_work = 0;
    for (int f = first; f <= last; ++f) {
        INFO("frame " << f);
        const TreeCost before = bomb.tree.cost();
        const double next_build_ms = policy.expected_build_ms(bomb.tree.history(f));
        INFO("before: build " << before.build_ms << " ms, next build " << next_build_ms
                              << " ms, lost " << before.lost_ms << " ms, baseline work "
                              << before.baseline_work);
        const FrameResult r = step(seq, policy, f);
        if (f == first) {
            CHECK(bomb.tree.built_frame() == first);
            first_work = r.work_per_ray;
        } else {
            // The rule as the tree saw it before this frame: rebuilt exactly when the time lost
            // since the last build exceeded the expected time of the build auto would make.
            const bool rebuilt = bomb.tree.built_frame() == f;
            CHECK(rebuilt == (before.lost_ms > next_build_ms));
            if (rebuilt) {
                ++later_builds;
                CHECK(r.trees.rebuilds > 0);
                // This frame's render was the new tree's baseline.
                CHECK(bomb.tree.cost().baseline_work == r.work_in(bomb_id));
                CHECK(bomb.tree.cost().lost_ms == 0);
            }
        }
        most_work = std::max(most_work, r.work_per_ray);
        CHECK(ground.tree.built_frame() == first);  // no deformers: never rebuilt
    }
    INFO("work per ray: first frame " << first_work << ", most " << most_work);
    // Refit of an exploding mesh balloons its boxes: the traversal work must have grown.
    CHECK(most_work > 1.5 * first_work);
    CHECK(later_builds > 0);
    CHECK(bomb.tree.built_frame() > first);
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
    const size_t still_id = size_t(&still - seq.scene.meshes.data());
    REQUIRE(still.animated());  // animated, but the deformer is the identity
    const int first = 5, last = 24;
    double first_work = -1, first_still_work = -1;
    for (int f = first; f <= last; ++f) {
        INFO("frame " << f);
        const FrameResult r = step(seq, policy, f);
        if (f == first) {
            first_work = r.work_per_ray;
            first_still_work = r.work_in(still_id);
            CHECK(r.trees.rebuilds == 3);  // two meshes and the top tree
            continue;
        }
        // The same tree over the same triangles: the same traversal, so nothing is lost.
        CHECK(r.work_per_ray == first_work);
        CHECK(r.work_in(still_id) == first_still_work);
        CHECK(r.trees.rebuilds == 0);
        CHECK(still.tree.built_frame() == first);
        CHECK(ground.tree.built_frame() == first);
        CHECK(seq.scene.top.built_frame() == first);
        CHECK(still.tree.cost().lost_ms == 0);
        CHECK(still.tree.cost().baseline_work == first_still_work);
        CHECK(seq.scene.top.cost().lost_ms == 0);
    }
}

TEST_CASE("auto does not rebuild a still mesh because another mesh degrades the frame",
          "[policy][auto][scene]") {
    // Each tree follows the policy on its own: record_render_cost charges a tree only for the
    // growth of its own work, and only while its boxes differ from their build, so the still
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
        still_builds += f > 0 && still.tree.built_frame() == f;
    }
    INFO("the exploding mesh was last built at frame " << bomb.tree.built_frame());
    CHECK(still_builds == 0);
    CHECK(still.tree.built_frame() == 0);
}

namespace {

// `count` exploding icospheres of radius 0.4 in a row along x, `spacing` apart and centred on
// x = 0, each its own mesh and instance, and nothing else.
std::string exploding_row(int count, float spacing = 1) {
    std::string meshes;
    for (int k = 0; k < count; ++k) {
        const std::string name = "bomb" + std::to_string(k);
        meshes += "[[meshes]]\nname = \"" + name +
                  "\"\nicosphere = { level = 3, radius = 0.4 }\n"
                  "deform = [{ type = \"explode\", speed = 2.5, spin = 8, seed = " +
                  std::to_string(k + 3) + " }]\n[[instances]]\nmesh = \"" + name +
                  "\"\ntranslate = [" +
                  std::to_string(spacing * (float(k) - 0.5f * float(count - 1))) + ", 0, 0]\n";
    }
    return small_sequence(24, meshes, 96, 72, false);
}

// The render time lost so far, summed over every tree of the scene.
double total_lost(const Scene& s) {
    double sum = s.top.cost().lost_ms;
    for (const MeshObject& m : s.meshes) sum += m.tree.cost().lost_ms;
    return sum;
}

}  // namespace

TEST_CASE("auto charges a frame's lost time once, however many trees degrade",
          "[policy][auto][scene]") {
    // Three meshes degrade together under refit. Whatever their shares, the time charged to all
    // trees for one frame cannot exceed that frame's render time; charging every degraded tree
    // the whole frame's loss counts it once per tree. The render time is fixed so that the test
    // rests on the counted work alone.
    TempDir d;
    Sequence seq = load_sequence(d.write("row.toml", exploding_row(3)));
    const RebuildPolicy policy = RebuildPolicy::parse("refit");
    const double render_ms = 10;
    double lost = 0, first_work = 0, most_work = 0;
    for (int f = 0; f < 20; ++f) {
        INFO("frame " << f);
        const SequenceSettings& s = seq.settings;
        update_scene(seq.scene, f, s.time_of(f), policy, s.build);
        RenderCounters counters;
        render_frame(seq.scene, {s.width, s.height, s.samples, uint32_t(f)}, counters);
        const double work = double(counters.work()) / double(counters.rays());
        if (f == 0) first_work = work;
        most_work = std::max(most_work, work);
        record_render_cost(seq.scene, render_ms, counters.frame_work());
        const double now = total_lost(seq.scene);
        CHECK(now - lost <= render_ms * (1 + 1e-12));
        lost = now;
    }
    INFO("work per ray: first frame " << first_work << ", most " << most_work);
    // The trace must degrade enough that counting the loss three times would exceed the frame.
    CHECK(most_work > 2 * first_work);
    CHECK(lost > 0);
}

TEST_CASE("the trees sharing a frame are charged at most its render time", "[policy][auto]") {
    // Random trees splitting one frame's work (and the top tree's rest): each is charged the
    // growth of its own part over its baseline, so their charges add up to the frame's loss
    // counted once, and never to more than the frame took.
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> unit(0, 1);
    for (int trial = 0; trial < 200; ++trial) {
        INFO("trial " << trial);
        const size_t trees = 1 + rng() % 6;
        std::vector<TreeCost> costs(trees);
        std::vector<double> work(trees);
        double frame_work = 20 * unit(rng), growth = 0;
        for (size_t k = 0; k < trees; ++k) {
            const double baseline = 30 * unit(rng);
            work[k] = baseline * (0.5 + 3 * unit(rng));
            frame_work += work[k];
            growth += std::max(0.0, work[k] - baseline);
            costs[k].on_build(1);
            costs[k].on_render(1, baseline, 1);
        }
        const double render_ms = 1 + 99 * unit(rng);
        double charged = 0;
        for (size_t k = 0; k < trees; ++k) {
            costs[k].on_render(render_ms, work[k], frame_work);
            charged += costs[k].lost_ms;
        }
        CHECK(charged == Approx(render_ms * growth / frame_work));
        CHECK(charged <= render_ms * (1 + 1e-12));
    }
}

TEST_CASE("each mesh's counted work is the work of its own walks", "[policy][auto][render]") {
    // No lights: only primary rays. Two instances either side of the camera's x = 0, so that no
    // ray meets both, each in a leaf of the top tree of its own: a ray walks a mesh only where it
    // enters its instance's box, so each mesh's tests are exactly those of the scene with its
    // instance alone, and the rest of the work is the top tree's.
    TempDir d;
    Sequence both = load_sequence(d.write("row.toml", exploding_row(2, 3)));
    both.scene.lights.clear();
    const RebuildPolicy policy = RebuildPolicy::parse("refit");
    const SequenceSettings& s = both.settings;
    int frames = 0;
    for (int f = 0; f < 12; ++f) {
        INFO("frame " << f);
        update_scene(both.scene, f, s.time_of(f), policy, s.build);
        if (instance_world_box(both.scene, 0).max.x >= 0 ||
            instance_world_box(both.scene, 1).min.x <= 0)
            break;  // the pieces have crossed x = 0
        ++frames;
        const RenderSettings rs{s.width, s.height, s.samples, uint32_t(f)};
        RenderCounters together;
        render_frame(both.scene, rs, together);
        REQUIRE(together.mesh_work.size() == 2);
        CHECK(together.mesh_work[0] + together.mesh_work[1] < together.work());
        const std::vector<Instance> all = both.scene.instances;
        const MaintainedTree top = both.scene.top;
        for (uint32_t k = 0; k < 2; ++k) {
            // The scene of instance k alone, with its own top tree.
            Scene& alone = both.scene;
            alone.instances = {all[k]};
            const Aabb box = instance_world_box(alone, 0);
            alone.top.rebuild(f, std::span<const Aabb>(&box, 1), s.build);
            RenderCounters own;
            render_frame(alone, rs, own);
            alone.instances = all;
            alone.top = top;
            INFO("mesh " << k);
            CHECK(together.mesh_work[k] == own.mesh_work[k]);
            CHECK(own.mesh_work[k] > 0);
            CHECK(own.mesh_work[k] < own.work());
            CHECK(own.mesh_work[1 - k] == 0);
        }
    }
    CHECK(frames >= 3);
}

TEST_CASE("the top tree's tests are the rest of the work, for few instances and many",
          "[policy][auto][render]") {
    // Rays walk the top tree, alone and in packets: its box tests are counted in no mesh, and
    // every mesh hit by some ray counts some.
    for (const int count : {2, 12}) {
        INFO(count << " instances");
        TempDir d;
        Sequence seq = load_sequence(d.write("row.toml", exploding_row(count, 0.35f)));
        const SequenceSettings& s = seq.settings;
        update_scene(seq.scene, 0, 0, RebuildPolicy::parse("refit"), s.build);
        RenderCounters c;
        render_frame(seq.scene, {s.width, s.height, s.samples, 0}, c);
        REQUIRE(c.mesh_work.size() == size_t(count));
        uint64_t in_meshes = 0;
        for (uint64_t w : c.mesh_work) {
            CHECK(w > 0);
            in_meshes += w;
        }
        CHECK(in_meshes < c.work());
    }
}

TEST_CASE("a tree is charged the frame's loss in proportion to its own work",
          "[policy][auto][scene]") {
    // One instance: the mesh tree does nearly all of the frame's work, and its charge is
    // render_ms * (its work - its baseline) / the frame's work, all per ray, from the counters.
    TempDir d;
    Sequence seq = load_sequence(d.write("one.toml", exploding_row(1)));
    const RebuildPolicy policy = RebuildPolicy::parse("refit");
    const SequenceSettings& s = seq.settings;
    const MeshObject& bomb = seq.scene.meshes[0];
    const double render_ms = 10;
    double first_work = 0, lost = 0;
    for (int f = 0; f < 12; ++f) {
        INFO("frame " << f);
        update_scene(seq.scene, f, s.time_of(f), policy, s.build);
        RenderCounters counters;
        render_frame(seq.scene, {s.width, s.height, s.samples, uint32_t(f)}, counters);
        record_render_cost(seq.scene, render_ms, counters.frame_work());
        const double rays = double(counters.rays());
        const double work = double(counters.work()) / rays;
        const double own = double(counters.mesh_work.at(0)) / rays;
        CHECK((own > 0 && own < work));
        if (f == 0) {
            first_work = own;
            CHECK(bomb.tree.cost().baseline_work == own);
            continue;
        }
        const double expected = own > first_work ? render_ms * (own - first_work) / work : 0;
        CHECK(bomb.tree.cost().lost_ms - lost == Approx(expected).margin(1e-12));
        lost = bomb.tree.cost().lost_ms;
    }
    CHECK(lost > 0);
}
