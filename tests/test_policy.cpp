// Rebuild policies: the parser's errors, each rule's decision on fixed traces of tree history,
// combinations as unions, the comma list, and update_scene applying a policy to real trees.
#include <catch2/catch.hpp>
#include <cmath>
#include <glm/gtc/matrix_transform.hpp>
#include <memory>
#include <set>

#include "bvh/mesh_bvh.h"
#include "bvh/metrics.h"
#include "policy/policy.h"
#include "scene/frame_update.h"
#include "test_support.h"
#include "trace_support.h"

using namespace dr;
using namespace tracetest;

namespace {

std::string parse_error(const std::string& spelling) {
    try {
        RebuildPolicy::parse(spelling);
    } catch (const InputError& e) {
        return e.what();
    }
    return "<no error>";
}

// Drives a policy over a trace the way frame_update does: frame 0 builds; before refitting the
// policy may rebuild outright; after refitting, rules that measure the tree compare its value now
// with its value at the last build. `volume[f]` and `sah[f]` are what the refit tree would measure
// on frame f (a rebuild resets the reference to that frame's value). Returns the build frames.
std::vector<int> simulate(const RebuildPolicy& p, const std::vector<double>& volume,
                          const std::vector<double>& sah) {
    std::vector<int> builds;
    int last = -1;
    for (int f = 0; f < int(volume.size()); ++f) {
        bool build = last < 0;
        if (!build) {
            TreeHistory h;
            h.frames_since_build = uint32_t(f - last);
            if (p.rebuild_before_refit(h)) {
                build = true;
            } else if (p.measures_tree()) {
                h.volume_ratio = volume[f] / volume[last];
                h.sah_ratio = sah[f] / sah[last];
                build = p.rebuild_after_refit(h);
            }
        }
        if (build) {
            builds.push_back(f);
            last = f;
        }
    }
    return builds;
}

}  // namespace

TEST_CASE("policy decisions on tree histories", "[policy]") {
    SECTION("policy rules decide on a single frame's history") {
        auto h = [](uint32_t since, double vol = 1, double sah = 1) {
            TreeHistory t;
            t.frames_since_build = since;
            t.volume_ratio = vol;
            t.sah_ratio = sah;
            return t;
        };
        const RebuildPolicy refit = RebuildPolicy::parse("refit");
        const RebuildPolicy rebuild = RebuildPolicy::parse("rebuild");
        const RebuildPolicy every3 = RebuildPolicy::parse("every:3");
        const RebuildPolicy vol = RebuildPolicy::parse("volume:1.5");
        const RebuildPolicy sah = RebuildPolicy::parse("sah:1.2");
        for (uint32_t since : {1u, 2u, 3u, 7u, 1000u}) {
            INFO("frames since build " << since);
            CHECK_FALSE(refit.rebuild_before_refit(h(since, 100, 100)));
            CHECK_FALSE(refit.rebuild_after_refit(h(since, 100, 100)));
            CHECK(rebuild.rebuild_before_refit(h(since)));
            CHECK(every3.rebuild_before_refit(h(since)) == (since >= 3));
            CHECK_FALSE(every3.rebuild_after_refit(h(since, 100, 100)));
            // Tree-measuring rules never decide before the refit.
            CHECK_FALSE(vol.rebuild_before_refit(h(since, 100, 100)));
            CHECK_FALSE(sah.rebuild_before_refit(h(since, 100, 100)));
        }
        // "exceeds": strictly greater than G.
        CHECK_FALSE(vol.rebuild_after_refit(h(1, 1.5)));
        CHECK(vol.rebuild_after_refit(h(1, 1.5000001)));
        CHECK_FALSE(vol.rebuild_after_refit(h(1, 1.4, 100)));  // volume ignores the SAH ratio
        CHECK_FALSE(sah.rebuild_after_refit(h(1, 1, 1.2)));
        CHECK(sah.rebuild_after_refit(h(1, 1, 1.21)));
        CHECK_FALSE(sah.rebuild_after_refit(h(1, 100, 1.1)));  // sah ignores the volume ratio
    }
    SECTION("each policy rebuilds on exactly the frames its rule says over a fixed trace") {
        // What the refit tree measures each frame (absolute values; ratios are taken against the
        // frame of the last build).
        const std::vector<double> volume = {10, 11, 12, 16, 17, 18, 30, 31, 32, 33, 34, 35, 60};
        const std::vector<double> sah = {5, 5.5, 6, 6.2, 7, 9, 9.05, 9.2, 9.3, 12, 12, 12, 12};
        const int n = int(volume.size());
        auto all = [&] {
            std::vector<int> v(n);
            for (int i = 0; i < n; ++i) v[i] = i;
            return v;
        };
        using V = std::vector<int>;
        CHECK(simulate(RebuildPolicy::parse("refit"), volume, sah) == V{0});
        CHECK(simulate(RebuildPolicy::parse("rebuild"), volume, sah) == all());
        CHECK(simulate(RebuildPolicy::parse("every:1"), volume, sah) == all());
        CHECK(simulate(RebuildPolicy::parse("every:3"), volume, sah) == (V{0, 3, 6, 9, 12}));
        CHECK(simulate(RebuildPolicy::parse("every:5"), volume, sah) == (V{0, 5, 10}));
        CHECK(simulate(RebuildPolicy::parse("every:100"), volume, sah) == V{0});
        // volume:1.5 -- from 10: 16 > 15 at frame 3; from 16: 30 > 24 at 6; from 30: 60 > 45 at 12.
        CHECK(simulate(RebuildPolicy::parse("volume:1.5"), volume, sah) == (V{0, 3, 6, 12}));
        // volume:1.1 -- from 10: 12 > 11 at 2; from 12: 16 at 3; from 16: 18 at 5; from 18: 30 at
        // 6; from 30: 34 > 33 at 10; from 34: 60 at 12.
        CHECK(simulate(RebuildPolicy::parse("volume:1.1"), volume, sah) ==
              (V{0, 2, 3, 5, 6, 10, 12}));
        // sah:1.3 -- from 5: 7 > 6.5 at 4; from 7: 9.2 > 9.1 at 7; from 9.2: 12 > 11.96 at 9.
        CHECK(simulate(RebuildPolicy::parse("sah:1.3"), volume, sah) == (V{0, 4, 7, 9}));
        // A combination fires when either member would: from 0 (10), volume at 3 before every:4's
        // 4; from 3 (16), volume at 6 (30 > 24) before 7; from 6 (30), every:4 at 10 before
        // volume's 12; from 10 (34), volume at 12 (60 > 51) before 14.
        CHECK(simulate(RebuildPolicy::parse("volume:1.5+every:4"), volume, sah) ==
              (V{0, 3, 6, 10, 12}));
        CHECK(simulate(RebuildPolicy::parse("every:4+volume:1.5"), volume, sah) ==
              (V{0, 3, 6, 10, 12}));
        CHECK(simulate(RebuildPolicy::parse("refit+every:5"), volume, sah) == (V{0, 5, 10}));
        CHECK(simulate(RebuildPolicy::parse("refit+rebuild"), volume, sah) == all());
    }
    SECTION("a combination's decision is the OR of its members' on every history") {
        const std::vector<std::string> members = {"volume:1.5", "every:4", "sah:1.2", "refit"};
        std::vector<RebuildPolicy> single;
        for (const auto& m : members) single.push_back(RebuildPolicy::parse(m));
        for (int mask = 1; mask < (1 << int(members.size())); ++mask) {
            std::string spelling;
            std::vector<const RebuildPolicy*> parts;
            for (size_t i = 0; i < members.size(); ++i)
                if (mask & (1 << i)) {
                    spelling += (spelling.empty() ? "" : "+") + members[i];
                    parts.push_back(&single[i]);
                }
            const RebuildPolicy combo = RebuildPolicy::parse(spelling);
            INFO(spelling);
            for (uint32_t since : {1u, 3u, 4u, 9u})
                for (double vol : {1.0, 1.5, 1.6, 3.0})
                    for (double sah : {1.0, 1.2, 1.3}) {
                        TreeHistory h;
                        h.frames_since_build = since;
                        h.volume_ratio = vol;
                        h.sah_ratio = sah;
                        bool before = false, after = false, measures = false;
                        for (const RebuildPolicy* p : parts) {
                            before = before || p->rebuild_before_refit(h);
                            after = after || p->rebuild_after_refit(h);
                            measures = measures || p->measures_tree();
                        }
                        CHECK(combo.rebuild_before_refit(h) == before);
                        CHECK(combo.rebuild_after_refit(h) == after);
                        CHECK(combo.measures_tree() == measures);
                    }
        }
    }
}

TEST_CASE("policy parser: errors, rules and lists", "[policy]") {
    SECTION("bad spellings are InputErrors that quote the spelling") {
        const std::string volume = parse_error("volume:abc");
        CHECK_THAT(volume, Catch::Contains("volume:abc") && Catch::Contains("greater than 1"));
        CHECK_THAT(parse_error("sah:abc"),
                   Catch::Contains("sah:abc") && Catch::Contains("greater than 1"));
        for (const std::string bad : {"every:0", "every:1.5", "every:-2", "every:", "every",
                                      "every:x", "every: 3", "every:3 "}) {
            INFO(bad);
            CHECK_THAT(parse_error(bad), Catch::Contains(bad) && Catch::Contains("every:N"));
        }
        for (const std::string bad : {"volume:1", "volume:0.5", "volume:", "volume:inf",
                                      "volume:nan", "volume:1e999", "sah:1", "sah:-3", "sah:2x"}) {
            INFO(bad);
            CHECK_THAT(parse_error(bad), Catch::Contains(bad) && Catch::Contains("greater than 1"));
        }
        for (const std::string bad : {"bogus", "Refit", "REBUILD", "every3", "auto:2", "refit:1"}) {
            INFO(bad);
            CHECK_THAT(parse_error(bad), Catch::Contains(bad) && Catch::Contains("unknown"));
        }
        for (const std::string bad : {"", "refit+", "+refit", "every:3++refit", "+"}) {
            INFO("'" << bad << "'");
            CHECK_THAT(parse_error(bad),
                       Catch::Contains("'" + bad + "'") && Catch::Contains("empty"));
        }
        // A bad member of a combination is named.
        CHECK_THAT(parse_error("every:4+volume:abc"), Catch::Contains("volume:abc"));
        CHECK_THROWS_AS(RebuildPolicy::parse("every:4+bogus"), InputError);
    }
    SECTION("good spellings give their rules") {
        using K = PolicyRule::Kind;
        const RebuildPolicy p = RebuildPolicy::parse("volume:1.5+every:20+sah:1.25+refit+rebuild");
        CHECK(p.spelling() == "volume:1.5+every:20+sah:1.25+refit+rebuild");
        REQUIRE(p.rules().size() == 5);
        CHECK(p.rules()[0].kind == K::volume);
        CHECK(p.rules()[0].param == 1.5);
        CHECK(p.rules()[1].kind == K::every);
        CHECK(p.rules()[1].param == 20);
        CHECK(p.rules()[2].kind == K::sah);
        CHECK(p.rules()[2].param == 1.25);
        CHECK(p.rules()[3].kind == K::refit);
        CHECK(p.rules()[4].kind == K::rebuild);
        CHECK(RebuildPolicy::parse("every:1").rules()[0].param == 1);
        CHECK(RebuildPolicy::parse("volume:1.0001").rules()[0].param == 1.0001);

        CHECK_FALSE(RebuildPolicy::parse("refit").measures_tree());
        CHECK_FALSE(RebuildPolicy::parse("rebuild").measures_tree());
        CHECK_FALSE(RebuildPolicy::parse("every:5").measures_tree());
        CHECK(RebuildPolicy::parse("volume:2").measures_tree());
        CHECK(RebuildPolicy::parse("sah:2").measures_tree());
        CHECK(RebuildPolicy::parse("every:5+sah:2").measures_tree());
    }
    SECTION("repair rules and a policy's own builder") {
        using K = PolicyRule::Kind;
        const TreeHistory h;
        const RebuildPolicy p = RebuildPolicy::parse("partial:1.5+rotate+every:10@lbvh");
        REQUIRE(p.rules().size() == 3);
        CHECK(p.rules()[0].kind == K::partial);
        CHECK(p.rules()[0].param == 1.5);
        CHECK(p.rules()[1].kind == K::rotate);
        CHECK(p.rotates(h));
        CHECK(p.partial_growth(h) == 1.5);
        REQUIRE(p.builder());
        CHECK(*p.builder() == SplitStrategy::lbvh);
        CHECK(p.rebuild_builder(h, SplitStrategy::sah) == SplitStrategy::lbvh);
        CHECK(RebuildPolicy::parse("partial:3+partial:1.2").partial_growth(h) == 1.2);
        const RebuildPolicy plain = RebuildPolicy::parse("every:10");
        CHECK_FALSE(plain.rotates(h));
        CHECK(plain.partial_growth(h) == 0);
        CHECK_FALSE(plain.builder());
        CHECK(plain.rebuild_builder(h, SplitStrategy::midpoint) == SplitStrategy::midpoint);
        CHECK(RebuildPolicy::parse("rebuild@sah").rebuild_builder(h, SplitStrategy::lbvh) ==
              SplitStrategy::sah);
        for (const std::string bad : {"partial:1", "partial:", "partial:x", "partial"}) {
            INFO(bad);
            CHECK_THAT(parse_error(bad), Catch::Contains(bad) && Catch::Contains("partial:G"));
        }
        CHECK_THAT(parse_error("rotate:2"), Catch::Contains("unknown"));
        for (const std::string bad : {"rebuild@", "rebuild@bogus", "@lbvh"}) {
            INFO(bad);
            CHECK_THROWS_AS(RebuildPolicy::parse(bad), InputError);
        }
        CHECK_THAT(parse_error("every:5@fast"),
                   Catch::Contains("every:5@fast") && Catch::Contains("builder"));
    }
    SECTION("parse_policy_list splits on commas") {
        const auto list = parse_policy_list("refit,every:3,volume:1.5+sah:2,rebuild");
        REQUIRE(list.size() == 4);
        CHECK(list[0].spelling() == "refit");
        CHECK(list[1].spelling() == "every:3");
        CHECK(list[2].spelling() == "volume:1.5+sah:2");
        CHECK(list[2].rules().size() == 2);
        CHECK(list[3].spelling() == "rebuild");
        REQUIRE(parse_policy_list("sah:1.1").size() == 1);
        CHECK_THROWS_AS(parse_policy_list(""), InputError);
        CHECK_THROWS_AS(parse_policy_list("refit,,rebuild"), InputError);
        CHECK_THROWS_AS(parse_policy_list("refit,"), InputError);
        try {
            parse_policy_list("refit,every:0");
            FAIL("no error");
        } catch (const InputError& e) {
            CHECK_THAT(e.what(), Catch::Contains("every:0"));
        }
    }
}

namespace {

// A travelling wave along x that moves points along y: the test's own deformer, a pure function
// of the point and t.
struct TestWave : anim::Deformer {
    float amplitude, wavelength, speed;
    TestWave(float a, float w, float s) : amplitude(a), wavelength(w), speed(s) {}
    void apply(std::span<glm::vec3> points, const anim::RestInfo&, float t) const override {
        for (glm::vec3& p : points)
            p.y += amplitude * std::sin(6.2831853f * (p.x - speed * t) / wavelength);
    }
};

// One animated icosphere (a travelling wave, so its tree degrades under refit) and one static
// box, each placed once.
Scene deforming_scene(float amplitude = 0.15f, int level = 2) {
    Scene s;
    {
        MeshObject obj;
        obj.name = "blob";
        obj.mesh = make_icosphere(level);
        obj.deformers.push_back(std::make_unique<TestWave>(amplitude, 0.6f, 2.f));
        prepare_mesh_object(obj);
        s.meshes.push_back(std::move(obj));
    }
    {
        MeshObject obj;
        obj.name = "ground";
        obj.mesh = make_box(4, 0.1f, 4);
        obj.smooth = false;
        prepare_mesh_object(obj);
        s.meshes.push_back(std::move(obj));
    }
    for (uint32_t m = 0; m < 2; ++m) {
        Instance inst;
        inst.mesh = m;
        set_transform(inst, glm::translate(glm::mat4(1), glm::vec3(0, m == 0 ? 1.2f : 0.f, 0)));
        s.instances.push_back(inst);
    }
    s.scale = 6;
    return s;
}

void check_trees_valid(const Scene& s, int frame) {
    for (const MeshObject& obj : s.meshes) {
        INFO("frame " << frame << " mesh " << obj.name);
        CHECK(validate(obj.tree.bvh(), triangle_boxes(obj.mesh)).empty());
    }
    std::vector<Aabb> boxes;
    for (uint32_t i = 0; i < s.instances.size(); ++i) boxes.push_back(instance_world_box(s, i));
    INFO("frame " << frame << " top tree");
    CHECK(validate(s.top.bvh(), boxes).empty());
}

}  // namespace

TEST_CASE("update_scene applies the rebuild policy to every tree", "[policy][scene]") {
    SECTION(
        "update_scene: every:3 rebuilds on frames 0, 3, 6 and so on, refit only on frame 0, "
        "rebuild on all") {
        const BuildOptions build;
        struct Case {
            std::string policy;
            std::set<int> build_frames;
        };
        for (const Case& c :
             {Case{"every:3", {0, 3, 6, 9}}, Case{"refit", {0}},
              Case{"rebuild", {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10}}, Case{"every:4", {0, 4, 8}}}) {
            INFO("policy " << c.policy);
            Scene s = deforming_scene();
            const RebuildPolicy policy = RebuildPolicy::parse(c.policy);
            std::set<int> built;
            for (int f = 0; f <= 10; ++f) {
                const TreeFrameStats st = update_scene(s, f, float(f) / 24.f, policy, build);
                INFO("frame " << f);
                if (st.rebuilds > 0) built.insert(f);
                // Frame 0 builds all three trees (two meshes and the top); later frames touch only
                // the animated mesh and the top tree; the static box is left alone.
                if (f == 0) {
                    CHECK(st.rebuilds == 3);
                    CHECK(st.refits == 0);
                } else {
                    CHECK(st.rebuilds + st.refits == 2);
                    CHECK(st.rebuilds == (c.build_frames.count(f) ? 2u : 0u));
                }
                CHECK(s.meshes[0].tree.built_frame() == *std::prev(c.build_frames.upper_bound(f)));
                CHECK(s.meshes[1].tree.built_frame() == 0);
                check_trees_valid(s, f);
            }
            CHECK(built == c.build_frames);
        }
    }
    SECTION(
        "update_scene: volume:G rebuilds exactly when the refit tree's volume exceeds G times its "
        "value at the last build") {
        const BuildOptions build;
        const double G = 1.08;
        const RebuildPolicy policy = RebuildPolicy::parse("volume:1.08");
        Scene s = deforming_scene(0.25f);
        int rebuilt_later = 0, refit_frames = 0;
        for (int f = 0; f <= 16; ++f) {
            INFO("frame " << f);
            // The oracle: the tree as it stands, refit by hand to this frame's positions.
            Bvh before = s.meshes[0].tree.bvh();
            const TreeMetrics at_build = s.meshes[0].tree.metrics_at_build();
            update_scene(s, f, float(f) / 24.f, policy, build);
            const MeshObject& obj = s.meshes[0];
            if (f == 0) {
                CHECK(obj.tree.built_frame() == 0);
                continue;
            }
            refit(before, obj.mesh);
            const double ratio = compute_metrics(before).total_volume / at_build.total_volume;
            INFO("refit volume ratio " << ratio);
            CHECK((obj.tree.built_frame() == f) == (ratio > G));
            if (obj.tree.built_frame() == f) {
                ++rebuilt_later;
                // A fresh reference for the next frames.
                CHECK(compute_metrics(obj.tree.bvh()).total_volume ==
                      Approx(obj.tree.metrics_at_build().total_volume));
            } else {
                ++refit_frames;
            }
        }
        // The trace must exercise both outcomes, or the test proves nothing.
        CHECK(rebuilt_later > 0);
        CHECK(refit_frames > 0);
    }
}

// Every tree after every frame: valid (exact boxes bit for bit, every primitive once, children
// after parents), and its trace tree gives brute force's answers under every instruction set.
TEST_CASE("update_scene repairs refit trees: rotate, partial and a policy's own builder",
          "[policy][scene]") {
    BuildOptions build;
    build.leaf_size = 4;
    struct Case {
        std::string policy;
        int rotations, subtrees;  // 1: some, 0: none, -1: auto's to measure and choose
        bool rebuilds_after_0;
    };
    for (const Case& c : {Case{"rotate", 1, 0, false}, Case{"partial:1.02", 0, 1, false},
                          Case{"rotate+partial:1.02", 1, 1, false},
                          Case{"every:3@lbvh", 0, 0, true}, Case{"auto", -1, -1, false}}) {
        INFO("policy " << c.policy);
        Scene s = deforming_scene(0.3f, 4);
        const RebuildPolicy policy = RebuildPolicy::parse(c.policy);
        uint32_t rotations = 0, subtrees = 0, rebuilds = 0;
        for (int f = 0; f <= 8; ++f) {
            const TreeFrameStats st = update_scene(s, f, float(f) / 12.f, policy, build);
            rotations += st.rotations;
            subtrees += st.subtrees_rebuilt;
            if (f > 0) rebuilds += st.rebuilds;
            CHECK(st.subtree_prims <= s.meshes[0].mesh.triangle_count() * st.subtrees_rebuilt);
            CHECK((st.subtrees_rebuilt == 0) == (st.subtree_prims == 0));
            check_trees_valid(s, f);
            if (f % 4 != 0) continue;
            const TriangleMesh& mesh = s.meshes[0].mesh;
            const std::vector<Ray> rays = awkward_rays(mesh, 300, uint32_t(f + 1));
            const BruteForce expect(mesh, rays);
            CHECK(compare_with_brute_force(s.meshes[0].tree.trace(), rays, expect.closest,
                                           expect.any) == 0);
        }
        if (c.rotations >= 0) CHECK((rotations > 0) == bool(c.rotations));
        if (c.subtrees >= 0) CHECK((subtrees > 0) == bool(c.subtrees));
        if (c.rebuilds_after_0) {
            CHECK(rebuilds > 0);
            CHECK(s.meshes[0].tree.built_with() == SplitStrategy::lbvh);
        }
    }
}
