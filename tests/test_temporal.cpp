// Trees built for the frames ahead (bvh/build_temporal.h): the contract against the build frame,
// the SAH of an ordinary build with one sample, determinism, a lower summed SAH than a tree built
// on the first frame when the motion is known, exact refit, brute-force hits in every
// instruction set, and the temporal:K policy's frames against refit and rebuild, in one process
// and across --chunk splits.
#include <tbb/global_control.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <random>

#include "bvh/build_temporal.h"
#include "bvh/mesh_bvh.h"
#include "bvh/metrics.h"
#include "io/sequence.h"
#include "policy/maintained_tree.h"
#include "render_support.h"
#include "scene/frame_update.h"
#include "scene/frames_ahead.h"
#include "test_support.h"
#include "trace_support.h"

using namespace dr;
using namespace drtest;

namespace {

// Positions of a mesh at each of `times`, by `move(rest, t)`, as triangle boxes.
template <class Move>
std::vector<std::vector<Aabb>> boxes_over(TriangleMesh mesh, std::span<const float> times,
                                          Move&& move) {
    std::vector<std::vector<Aabb>> out;
    for (float t : times) {
        for (size_t i = 0; i < mesh.rest.size(); ++i) mesh.current[i] = move(mesh.rest[i], t);
        out.push_back(triangle_boxes(mesh));
    }
    return out;
}

std::vector<std::span<const Aabb>> spans_of(const std::vector<std::vector<Aabb>>& frames) {
    return {frames.begin(), frames.end()};
}

Bvh temporal(const std::vector<std::vector<Aabb>>& frames, const BuildOptions& o = {}) {
    BuildWorkspace ws;
    Bvh out;
    const std::vector<std::span<const Aabb>> spans = spans_of(frames);
    build_temporal_bvh(spans, o, ws, out);
    return out;
}

// One cloud of small triangles in which every other triangle moves +x and the rest -x: two
// clusters that start mixed and end apart, as two clusters passing through each other do halfway.
glm::vec3 split_apart(const glm::vec3& p, float t, size_t vertex) {
    const float dir = (vertex / 3) % 2 ? 1.f : -1.f;
    return p + glm::vec3(2.f * dir * t, 0, 0);
}

double summed_sah(const Bvh& bvh, const std::vector<std::vector<Aabb>>& frames) {
    double sum = 0;
    for (const std::vector<Aabb>& f : frames) sum += sah_cost_refit_to(bvh, f);
    return sum;
}

std::string seq_output_unused() {
    return "pattern = \"unused/f.####.png\"\nwidth = 48\nheight = 36\nsamples = 1";
}

const std::vector<float> kTimes = {0.f, 1.f / 3.f, 2.f / 3.f, 1.f};

}  // namespace

TEST_CASE("temporal tree: valid against the build frame, leaves within the leaf size",
          "[temporal]") {
    const TriangleMesh mesh = make_icosphere(4);
    for (int leaf : {1, 4, 16}) {
        BuildOptions o;
        o.leaf_size = leaf;
        const auto frames = boxes_over(mesh, kTimes, [](glm::vec3 p, float t) {
            const float a = 2.f * t * p.y;
            return glm::vec3(p.x * std::cos(a) - p.z * std::sin(a), p.y * (1 + t),
                             p.x * std::sin(a) + p.z * std::cos(a));
        });
        const Bvh bvh = temporal(frames, o);
        INFO("leaf size " << leaf);
        CHECK(validate(bvh, frames[0]).empty());
        CHECK(compute_metrics(bvh).max_leaf_size <= uint32_t(leaf));
        // Refit to any sample, the tree is still valid there.
        Bvh copy = bvh;
        refit_with_leaf_bounds(copy, [&](std::span<const uint32_t> ids, size_t) {
            Aabb b;
            for (uint32_t i : ids) b.grow(frames[3][i]);
            return b;
        });
        CHECK(validate(copy, frames[3]).empty());
    }
}

TEST_CASE("temporal tree: one sample costs what an ordinary SAH build costs", "[temporal]") {
    for (const tracetest::Case& c : tracetest::traverse_meshes()) {
        INFO(c.name);
        const std::vector<std::vector<Aabb>> one = {triangle_boxes(c.mesh)};
        const double t_cost = compute_metrics(temporal(one)).sah_cost;
        const double sah_cost = compute_metrics(build_bvh(one[0])).sah_cost;
        CHECK(t_cost <= 1.05 * sah_cost);
        CHECK(t_cost >= sah_cost / 1.05);
    }
}

TEST_CASE("temporal tree: the same tree with one thread or two", "[temporal]") {
    const TriangleMesh mesh = make_triangle_soup(60000, 0.02f, 5);
    const auto frames = boxes_over(mesh, kTimes, [](glm::vec3 p, float t) {
        return p + t * glm::vec3(std::sin(5 * p.y), p.x * p.x, 0.5f * p.z);
    });
    Bvh one, two;
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 1);
        one = temporal(frames);
    }
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 2);
        two = temporal(frames);
    }
    CHECK(same_bits(one, two));
    CHECK(validate(two, frames[0]).empty());
    // The workspace, reused, gives the same tree again.
    BuildWorkspace ws;
    Bvh again;
    const std::vector<std::span<const Aabb>> spans = spans_of(frames);
    build_temporal_bvh(spans, {}, ws, again);
    build_temporal_bvh(spans, {}, ws, again);
    CHECK(same_bits(one, again));
}

TEST_CASE("temporal tree: clusters moving apart cost less over the window", "[temporal]") {
    // make_triangle_soup gives every triangle its own three vertices, in triangle order.
    TriangleMesh moving = make_triangle_soup(6000, 0.02f, 11);
    std::vector<std::vector<Aabb>> frames;
    for (float t : kTimes) {
        for (size_t v = 0; v < moving.rest.size(); ++v)
            moving.current[v] = split_apart(moving.rest[v], t, v);
        frames.push_back(triangle_boxes(moving));
    }
    const double plain = summed_sah(build_bvh(frames[0]), frames);
    const double ahead = summed_sah(temporal(frames), frames);
    INFO("summed SAH: first-frame SAH tree " << plain << ", temporal tree " << ahead);
    CHECK(ahead < plain);
    // With the build frame alone it is no better than the first frame's SAH tree.
    const std::vector<std::vector<Aabb>> only_first = {frames[0]};
    CHECK(summed_sah(temporal(only_first), frames) > ahead);
}

TEST_CASE("temporal tree: refit equals a recomputation from scratch, bit for bit", "[temporal]") {
    TriangleMesh mesh = make_torus(1.f, 0.3f, 64, 32);
    auto twist = [](glm::vec3 p, float t) {
        const float a = 3.f * t * p.x;
        return glm::vec3(p.x, p.y * std::cos(a) - p.z * std::sin(a),
                         p.y * std::sin(a) + p.z * std::cos(a));
    };
    const auto frames = boxes_over(mesh, kTimes, twist);
    Bvh bvh = temporal(frames);
    for (float t : {0.5f, 1.5f}) {
        for (size_t i = 0; i < mesh.rest.size(); ++i) mesh.current[i] = twist(mesh.rest[i], t);
        refit(bvh, mesh);
        size_t wrong = 0;
        for (uint32_t n = 0; n < bvh.nodes.size(); ++n)
            wrong += !same_bits(bvh.nodes[n].box(), subtree_box(bvh, mesh, n));
        INFO("t = " << t);
        CHECK(wrong == 0);
        CHECK(validate(bvh, triangle_boxes(mesh)).empty());
    }
}

TEST_CASE("temporal tree: closest and any hits equal brute force in every instruction set",
          "[temporal]") {
    for (tracetest::Case& c : tracetest::traverse_meshes()) {
        INFO(c.name);
        TriangleMesh& mesh = c.mesh;
        const auto frames = boxes_over(mesh, kTimes, [](glm::vec3 p, float t) {
            return p + t * glm::vec3(0.3f * std::sin(4 * p.y), 0.2f * p.x, 0);
        });
        BuildOptions o;
        o.leaf_size = 4;
        Bvh bvh = temporal(frames, o);
        // Traced at a frame it was not built on: refit to the last sample.
        for (size_t i = 0; i < mesh.rest.size(); ++i)
            mesh.current[i] = mesh.rest[i] + glm::vec3(0.3f * std::sin(4 * mesh.rest[i].y),
                                                       0.2f * mesh.rest[i].x, 0);
        refit(bvh, mesh);
        const std::vector<Ray> rays = tracetest::awkward_rays(mesh, 1500, 3);
        const tracetest::BruteForce brute(mesh, rays);
        CHECK(tracetest::compare_with_brute_force(bvh, mesh, rays, brute.closest, brute.any) == 0);
        const MeshTraceTree tree = make_trace_tree(bvh, mesh);
        CHECK(tracetest::compare_with_brute_force(tree, rays, brute.closest, brute.any) == 0);
    }
}

TEST_CASE("temporal tree: bad samples are input errors", "[temporal]") {
    BuildWorkspace ws;
    Bvh out;
    CHECK_THROWS_AS(build_temporal_bvh({}, {}, ws, out), InputError);
    const std::vector<Aabb> a(3, Aabb{glm::vec3(0), glm::vec3(1)}), b(2, a[0]);
    const std::vector<std::span<const Aabb>> unequal = {a, b};
    CHECK_THROWS_AS(build_temporal_bvh(unequal, {}, ws, out), InputError);
    const std::vector<std::span<const Aabb>> many(kMaxTemporalSamples + 1, a);
    CHECK_THROWS_AS(build_temporal_bvh(many, {}, ws, out), InputError);
}

TEST_CASE("temporal:K parses and names its window", "[temporal]") {
    CHECK(RebuildPolicy::parse("temporal:8").temporal_window() == 8);
    CHECK(RebuildPolicy::parse("refit+temporal:3").temporal_window() == 3);
    CHECK(RebuildPolicy::parse("every:4").temporal_window() == 0);
    for (const char* bad : {"temporal", "temporal:", "temporal:0", "temporal:2.5", "temporal:x"})
        CHECK_THROWS_WITH(RebuildPolicy::parse(bad), Catch::Contains("temporal:K"));
    CHECK(window_samples(8, 15, 4) == std::vector<int64_t>{8, 10, 13, 15});
    CHECK(window_samples(8, 9, 4) == std::vector<int64_t>{8, 9});
    CHECK(window_samples(8, 8, 4) == std::vector<int64_t>{8});
}

namespace {

// Runs frames [from, to] of `seq` under `policy` as the frame loop does; returns each animated
// mesh's tree after every frame.
std::vector<std::vector<Bvh>> run_trees(Sequence& seq, const std::string& policy, int from,
                                        int to) {
    const SequenceSettings& s = seq.settings;
    FramesAhead ahead(s.first_frame, s.last_frame(), [&s](int64_t f) { return s.time_of(int(f)); });
    const RebuildPolicy p = RebuildPolicy::parse(policy);
    std::vector<std::vector<Bvh>> out;
    for (int f = from; f <= to; ++f) {
        update_scene(seq.scene, f, s.time_of(f), p, s.build, &ahead);
        std::vector<Bvh> trees;
        for (const MeshObject& m : seq.scene.meshes)
            if (m.animated()) trees.push_back(m.tree.bvh());
        out.push_back(trees);
    }
    return out;
}

}  // namespace

TEST_CASE("temporal:K builds once per window, the same trees when started inside a window",
          "[temporal]") {
    TempDir d;
    const std::string path = d.write("anim.toml", animated_sequence(seq_output_unused(), 12));
    Sequence whole = load_sequence(path);
    const SequenceSettings& s = whole.settings;
    FramesAhead ahead(s.first_frame, s.last_frame(), [&s](int64_t f) { return s.time_of(int(f)); });
    const RebuildPolicy p = RebuildPolicy::parse("temporal:4");
    std::vector<std::vector<Bvh>> trees;
    for (int f = 0; f < 12; ++f) {
        const TreeFrameStats st = update_scene(whole.scene, f, s.time_of(f), p, s.build, &ahead);
        INFO("frame " << f);
        // Blob and ring are built at each window's first frame (the ground only at frame 0;
        // the top tree rebuilds with the window too).
        if (f % 4 == 0)
            CHECK(st.rebuilds == (f == 0 ? 4u : 3u));
        else
            CHECK(st.rebuilds == 0);
        std::vector<Bvh> t;
        for (const MeshObject& m : whole.scene.meshes)
            if (m.animated()) {
                t.push_back(m.tree.bvh());
                CHECK(validate(m.tree.bvh(), triangle_boxes(m.mesh)).empty());
                CHECK(m.tree.built_frame() == f / 4 * 4);
            }
        trees.push_back(t);
    }
    for (int start : {5, 7, 9}) {
        INFO("started at frame " << start);
        Sequence part = load_sequence(path);
        const auto later = run_trees(part, "temporal:4", start, 11);
        for (size_t k = 0; k < later.size(); ++k)
            for (size_t m = 0; m < later[k].size(); ++m)
                CHECK(same_bits(later[k][m], trees[size_t(start) + k][m]));
    }
}

TEST_CASE("temporal:4 renders the frames of refit and rebuild, also across --chunk", "[temporal]") {
    TempDir d;
    const std::string seq = d.write(
        "anim.toml", animated_sequence("pattern = \"out/f.####.png\"\nwidth = 48\nheight = 36\n"
                                       "samples = 1",
                                       9));
    std::vector<std::string> dirs;
    for (const char* policy : {"refit", "rebuild", "temporal:4"}) {
        const CliResult r = run_deformray(
            d, "render " + sq(seq) + " -q --policy " + policy + " -o " +
                   sq((d.path() / ("whole_" + std::string(policy))).string() + "/f.####.png"));
        INFO(r.err);
        REQUIRE(r.code == 0);
    }
    for (int k = 0; k < 3; ++k) {
        const CliResult r = run_deformray(
            d, "render " + sq(seq) + " -q --policy temporal:4 --chunk " + std::to_string(k) +
                   "/3 -o " + sq((d.path() / "chunks").string() + "/f.####.png"));
        INFO(r.err);
        REQUIRE(r.code == 0);
    }
    for (int f = 0; f < 9; ++f) {
        const std::string name = frame_name("f", f, ".png");
        INFO(name);
        const Pixels ref = read_pixels((d.path() / "whole_refit" / name).string());
        REQUIRE(ref.ok);
        CHECK(same_pixels(read_pixels((d.path() / "whole_rebuild" / name).string()), ref));
        CHECK(same_pixels(read_pixels((d.path() / "whole_temporal:4" / name).string()), ref));
        CHECK(same_pixels(read_pixels((d.path() / "chunks" / name).string()), ref));
    }
}

namespace {

// A rippling sheet read as a mesh sequence; from frame 3 on it has finer faces.
TriangleMesh rippled_sheet(int frame) {
    TriangleMesh m = frame < 3 ? make_plane(1, 1, 6, 6) : make_plane(1, 1, 8, 8);
    for (glm::vec3& p : m.rest) p.z = 0.1f * float(frame) * std::sin(3.f * p.x + float(frame));
    m.current = m.rest;
    return m;
}

Scene sheet_scene() {
    Scene s;
    MeshObject obj;
    obj.name = "sheet";
    obj.mesh = rippled_sheet(0);
    obj.frame_source = rippled_sheet;
    prepare_mesh_object(obj);
    s.meshes.push_back(std::move(obj));
    Instance inst;
    set_transform(inst, glm::mat4(1));
    s.instances.push_back(inst);
    return s;
}

}  // namespace

TEST_CASE("frames ahead: a mesh sequence's boxes are its frames', up to a topology change",
          "[temporal]") {
    auto time_of = [](int64_t f) { return float(f) / 24.f; };
    // The oracle: each frame's boxes after the frame update moved the mesh there.
    std::vector<std::vector<Aabb>> expect;
    Scene moved = sheet_scene();
    for (int f = 0; f < 6; ++f) {
        update_scene(moved, f, time_of(f), RebuildPolicy::parse("refit"), {});
        expect.push_back(triangle_boxes(moved.meshes[0].mesh));
    }
    Scene s = sheet_scene();
    update_scene(s, 0, 0.f, RebuildPolicy::parse("refit"), {});
    FramesAhead ahead(0, 5, time_of);
    const std::vector<int64_t> frames = {0, 1, 2, 3, 4};
    const auto got = ahead.boxes(s.meshes[0], 0, frames);
    REQUIRE(got.size() == 3);  // frames 3 and 4 have other faces
    for (size_t k = 0; k < got.size(); ++k) {
        INFO("frame " << k);
        REQUIRE(got[k].size() == expect[k].size());
        size_t differ = 0;
        for (size_t i = 0; i < got[k].size(); ++i) differ += !same_bits(got[k][i], expect[k][i]);
        CHECK(differ == 0);
    }
    // Under temporal:4 every frame's tree is valid for its frame, through the topology change.
    Scene t = sheet_scene();
    FramesAhead ahead_t(0, 5, time_of);
    for (int f = 0; f < 6; ++f) {
        const TreeFrameStats st =
            update_scene(t, f, time_of(f), RebuildPolicy::parse("temporal:4"), {}, &ahead_t);
        INFO("frame " << f);
        CHECK(st.topology_changes == (f == 3 ? 1u : 0u));
        CHECK(validate(t.meshes[0].tree.bvh(), expect[size_t(f)]).empty());
        CHECK(t.meshes[0].tree.built_frame() == (f < 3 ? 0 : f < 4 ? 3 : 4));
    }
}

TEST_CASE("temporal:K windows start at the sequence's first frame", "[temporal]") {
    TempDir d;
    std::string text = animated_sequence(seq_output_unused(), 7);
    const std::string plain = "frames = { count = 7, fps = 12 }";
    REQUIRE(text.find(plain) == 0);
    text.replace(0, plain.size(), "frames = { start = 5, count = 7, fps = 12 }");
    Sequence seq = load_sequence(d.write("late.toml", text));
    const SequenceSettings& s = seq.settings;
    FramesAhead ahead(s.first_frame, s.last_frame(), [&s](int64_t f) { return s.time_of(int(f)); });
    const RebuildPolicy p = RebuildPolicy::parse("temporal:4");
    for (int f = 5; f <= 11; ++f) {
        update_scene(seq.scene, f, s.time_of(f), p, s.build, &ahead);
        INFO("frame " << f);
        for (const MeshObject& m : seq.scene.meshes) {
            if (!m.animated()) continue;
            CHECK(m.tree.built_frame() == (f < 9 ? 5 : 9));
            CHECK(validate(m.tree.bvh(), triangle_boxes(m.mesh)).empty());
        }
    }
}

namespace {

// Frames ahead whose boxes are all `boxes`, recording the frames each call asks for.
struct FrameRequests {
    explicit FrameRequests(std::span<const Aabb> b) : boxes(b) {}
    FutureBoxes future(int64_t first, int64_t last) {
        return {first, last, [this](std::span<const int64_t> asked) {
                    frames.emplace_back(asked.begin(), asked.end());
                    samples.assign(asked.size(), boxes);
                    return std::span<const std::span<const Aabb>>(samples);
                }};
    }
    std::span<const Aabb> boxes;
    std::vector<std::vector<int64_t>> frames;
    std::vector<std::span<const Aabb>> samples;
};

}  // namespace

TEST_CASE("temporal:K samples its window's frames, clamped to the last frame", "[temporal]") {
    TriangleMesh mesh = make_torus(1.f, 0.3f, 24, 12);
    const std::vector<Aabb> boxes = triangle_boxes(mesh);
    FrameRequests asked(boxes);
    const FutureBoxes future = asked.future(5, 11);
    MaintainedTree tree;
    BuildWorkspace ws;
    const RebuildPolicy p = RebuildPolicy::parse("temporal:4");
    for (int64_t f = 5; f <= 11; ++f) tree.update(f, p, false, mesh, {}, ws, &future);
    const std::vector<std::vector<int64_t>> expect = {{5, 6, 7, 8}, {9, 10, 11}};
    CHECK(asked.frames == expect);
    CHECK(validate(tree.bvh(), boxes).empty());
}

TEST_CASE("a window that starts at its build frame samples from there", "[temporal]") {
    TriangleMesh mesh = make_torus(1.f, 0.3f, 24, 12);
    const std::vector<Aabb> boxes = triangle_boxes(mesh);
    FrameRequests asked(boxes);
    const FutureBoxes future = asked.future(0, 20);
    MaintainedTree tree;
    BuildWorkspace ws;
    tree.rebuild_temporal(3, 6, false, future, mesh, {}, ws);
    CHECK(tree.built_frame() == 3);
    CHECK(tree.built_ahead());
    tree.rebuild_temporal(18, 6, false, future, mesh, {}, ws);  // clamped to the last frame
    const std::vector<std::vector<int64_t>> expect = {{3, 5, 6, 8}, {18, 19, 20}};
    CHECK(asked.frames == expect);
    CHECK(validate(tree.bvh(), boxes).empty());
    tree.rebuild(19, mesh, {}, ws);
    CHECK_FALSE(tree.built_ahead());
}

TEST_CASE("a tree knows how many frames are left to render", "[temporal][auto]") {
    TriangleMesh mesh = make_torus(1.f, 0.3f, 24, 12);
    const std::vector<Aabb> boxes = triangle_boxes(mesh);
    FrameRequests asked(boxes);
    FutureBoxes future = asked.future(0, 20);
    MaintainedTree tree;
    BuildWorkspace ws;
    const RebuildPolicy p = RebuildPolicy::parse("auto");
    tree.update(5, p, false, mesh, {}, ws, &future);
    CHECK(tree.history(6).frames_left == ~0u);  // not known
    future.render_end = 11;
    tree.update(6, p, false, mesh, {}, ws, &future);
    CHECK(tree.history(6).frames_left == 5);
    tree.update(7, p, false, mesh, {}, ws);  // without the frames ahead: not known
    CHECK(tree.history(7).frames_left == ~0u);
}
