// The builders terminate and produce valid trees on adversarial input, keep the structural
// contract (32-byte nodes, children after parents, leaf sizes, node counts), are deterministic;
// option checking and tree metrics. The linear builder (lbvh) also against brute-force tracing
// and the SAH builder's cost.
#include <tbb/global_control.h>
#include <tbb/task_arena.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <cstddef>
#include <cstring>

#include "io/sequence.h"
#include "test_support.h"
#include "trace_support.h"

using namespace dr;

namespace {

struct Shape {
    uint32_t depth = 0;
    uint32_t leaves = 0;
    uint32_t max_leaf = 0;
};

// Checks the structural contract with a walk of its own (independent of validate) and returns the
// tree's shape. Every primitive 0..n-1 must sit in exactly one leaf.
Shape check_structure(const Bvh& bvh, size_t n, int leaf_size) {
    Shape s;
    REQUIRE(bvh.nodes.size() >= 1);
    REQUIRE(bvh.nodes.size() <= 2 * n - 1);
    REQUIRE(bvh.prims.size() == n);
    std::vector<uint32_t> parents(bvh.nodes.size(), 0), level(bvh.nodes.size(), 0);
    std::vector<uint32_t> seen(n, 0);
    level[0] = 1;
    size_t bad_order = 0, bad_leaf = 0;
    for (uint32_t i = 0; i < bvh.nodes.size(); ++i) {
        const Node& node = bvh.nodes[i];
        if (node.count > 0) {
            ++s.leaves;
            s.max_leaf = std::max(s.max_leaf, node.count);
            s.depth = std::max(s.depth, level[i]);
            if (node.count > uint32_t(leaf_size) || size_t(node.first) + node.count > n) {
                ++bad_leaf;
                continue;
            }
            for (uint32_t k = 0; k < node.count; ++k) {
                const uint32_t p = bvh.prims[node.first + k];
                if (p < n) ++seen[p];
            }
        } else {
            // Children after the parent, both inside the array.
            if (node.first <= i || size_t(node.first) + 1 >= bvh.nodes.size()) {
                ++bad_order;
                continue;
            }
            for (uint32_t c : {node.first, node.first + 1}) {
                ++parents[c];
                level[c] = level[i] + 1;
            }
        }
    }
    CHECK(bad_order == 0);
    CHECK(bad_leaf == 0);
    CHECK(parents[0] == 0);
    size_t orphans = 0, in_one_leaf = 0;
    for (size_t i = 1; i < parents.size(); ++i) orphans += parents[i] != 1;
    for (uint32_t k : seen) in_one_leaf += k == 1;
    CHECK(orphans == 0);
    CHECK(in_one_leaf == n);
    if (bad_order == 0 && bad_leaf == 0 && orphans == 0) {
        // Every node's descendants fill the contiguous range that starts at its first child
        // (what refit's parallel sweep relies on): sizes and index spans, bottom-up.
        std::vector<uint32_t> below(bvh.nodes.size(), 0), last(bvh.nodes.size(), 0);
        size_t scattered = 0;
        for (size_t i = bvh.nodes.size(); i-- > 0;) {
            const Node& node = bvh.nodes[i];
            if (node.count > 0) continue;
            const uint32_t a = node.first, b = node.first + 1;
            below[i] = 2 + below[a] + below[b];
            last[i] = std::max({b, below[a] ? last[a] : a, below[b] ? last[b] : b});
            scattered += last[i] + 1 - node.first != below[i];
        }
        CHECK(scattered == 0);
    }
    // A binary tree: leaves = interior + 1.
    CHECK(2 * size_t(s.leaves) - 1 == bvh.nodes.size());
    CHECK(s.leaves >= (n + leaf_size - 1) / leaf_size);
    return s;
}

// Builds `boxes` with both builders at leaf sizes 1..8 and checks each tree thoroughly.
void check_all_builds(const std::vector<Aabb>& boxes, uint32_t max_depth = 128) {
    for (const BuildOptions& o : drtest::option_sets({1, 2, 3, 4, 5, 6, 7, 8})) {
        INFO(drtest::name_of(o) << ", " << boxes.size() << " primitives");
        const Bvh bvh = build_bvh(boxes, o);
        const Shape s = check_structure(bvh, boxes.size(), o.leaf_size);
        const std::vector<std::string> problems = validate(bvh, boxes);
        INFO((problems.empty() ? std::string() : problems.front()));
        CHECK(problems.empty());
        CHECK(s.depth <= max_depth);
        const TreeMetrics m = compute_metrics(bvh);
        CHECK(m.depth == s.depth);
        CHECK(m.depth <= 128);
        CHECK(m.node_count == bvh.nodes.size());
        CHECK(m.leaf_count == s.leaves);
        CHECK(m.max_leaf_size == s.max_leaf);
        CHECK(m.max_leaf_size <= uint32_t(o.leaf_size));
    }
}

std::vector<Aabb> boxes_of(const TriangleMesh& m) {
    return triangle_boxes(m);
}

}  // namespace

TEST_CASE("the node layout is 32 bytes: vec3 min, uint32 first, vec3 max, uint32 count",
          "[build]") {
    STATIC_REQUIRE(sizeof(Node) == 32);
    CHECK(offsetof(Node, min) == 0);
    CHECK(offsetof(Node, first) == 12);
    CHECK(offsetof(Node, max) == 16);
    CHECK(offsetof(Node, count) == 28);
}

TEST_CASE("build: all triangles identical (10000 copies of one)", "[build]") {
    TriangleMesh m = drtest::from_arrays({{0.1f, 0.2f, 0.3f}, {1.f, 0.2f, 0.3f}, {0.1f, 1.f, 0.5f}},
                                         std::vector<glm::uvec3>(10000, glm::uvec3(0, 1, 2)));
    check_all_builds(boxes_of(m), 1 + 14 + 1);  // identical centroids split at the median
}

TEST_CASE("build: all centroids on one plane, and on one line", "[build]") {
    std::mt19937 rng(2);
    std::uniform_real_distribution<float> u(0.f, 1.f);
    SECTION("flat triangles in z = 0") {
        std::vector<glm::vec3> v;
        std::vector<glm::uvec3> f;
        for (uint32_t i = 0; i < 3000; ++i) {
            const glm::vec3 c(u(rng), u(rng), 0.f);
            v.push_back(c);
            v.push_back(c + glm::vec3(0.01f * u(rng), 0.f, 0.f));
            v.push_back(c + glm::vec3(0.f, 0.01f * u(rng), 0.f));
            f.push_back({3 * i, 3 * i + 1, 3 * i + 2});
        }
        check_all_builds(boxes_of(drtest::from_arrays(v, f)));
    }
    SECTION("upright triangles of every height whose box centres lie in z = 0") {
        std::vector<glm::vec3> v;
        std::vector<glm::uvec3> f;
        for (uint32_t i = 0; i < 3000; ++i) {
            const float x = u(rng), y = u(rng), h = 2.f * u(rng) + 0.001f;
            v.push_back({x, y, -h});
            v.push_back({x + 0.01f, y, h});
            v.push_back({x, y + 0.01f, 0.f});
            f.push_back({3 * i, 3 * i + 1, 3 * i + 2});
        }
        const std::vector<Aabb> boxes = boxes_of(drtest::from_arrays(v, f));
        for (const Aabb& b : boxes) REQUIRE(b.center().z == 0.f);
        check_all_builds(boxes);
    }
    SECTION("centroids on the line x = y = z") {
        std::vector<Aabb> boxes;
        for (uint32_t i = 0; i < 3000; ++i) {
            const float t = u(rng), r = 0.5f * u(rng);
            boxes.push_back(Aabb{glm::vec3(t - r), glm::vec3(t + r)});
        }
        check_all_builds(boxes);
    }
}

TEST_CASE("build: one and two triangles, and none", "[build]") {
    const TriangleMesh one = drtest::from_arrays({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 2}});
    for (const BuildOptions& o : drtest::option_sets({1, 2, 4, 8})) {
        const Bvh bvh = build_bvh(one, o);
        REQUIRE(bvh.nodes.size() == 1);
        CHECK(bvh.nodes[0].count == 1);
        CHECK(bvh.nodes[0].first == 0);
        CHECK(bvh.prims == std::vector<uint32_t>{0});
        CHECK(drtest::same_bits(bvh.bounds(), Aabb{{0, 0, 0}, {1, 1, 0}}));
        CHECK(validate(bvh, triangle_boxes(one)).empty());
        CHECK(compute_metrics(bvh).depth == 1);
    }
    const TriangleMesh two = drtest::from_arrays(
        {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {5, 0, 0}, {6, 0, 0}, {5, 1, 0}}, {{0, 1, 2}, {3, 4, 5}});
    for (const BuildOptions& o : drtest::option_sets({1, 2, 4, 8})) {
        INFO(drtest::name_of(o));
        const Bvh bvh = build_bvh(two, o);
        check_structure(bvh, 2, o.leaf_size);
        CHECK(validate(bvh, triangle_boxes(two)).empty());
        CHECK(bvh.nodes.size() == (o.leaf_size == 1 ? 3u : 1u));
    }
    const Bvh none = build_bvh(std::vector<Aabb>{});
    CHECK(none.empty());
    CHECK(none.bounds().empty());
    CHECK(validate(none, std::vector<Aabb>{}).empty());
    CHECK(compute_metrics(none).node_count == 0);
    // Tracing an empty tree finds nothing.
    TraceCounters c;
    Ray r;
    TriangleMesh empty_mesh;
    CHECK_FALSE(trace_closest(none, empty_mesh, r, c).found());
    CHECK_FALSE(trace_any(none, empty_mesh, r, c));
}

TEST_CASE("build: exponentially spaced triangles stay within the depth cap", "[build]") {
    SECTION("x = 2^(i/4), sizes in proportion, from 2^-100 to 2^100") {
        std::vector<glm::vec3> v;
        std::vector<glm::uvec3> f;
        for (int i = -400; i <= 400; ++i) {
            const float x = std::exp2(float(i) / 4.f), s = 0.1f * x;
            const uint32_t b = uint32_t(v.size());
            v.push_back({x, 0, 0});
            v.push_back({x + s, 0, 0});
            v.push_back({x, s, s});
            f.push_back({b, b + 1, b + 2});
        }
        TriangleMesh m = drtest::from_arrays(v, f);
        check_all_builds(boxes_of(m));
        // The deep tree still traces exactly like brute force (the fixed stack suffices).
        for (const BuildOptions& o : drtest::option_sets({1, 4})) {
            INFO(drtest::name_of(o));
            const Bvh bvh = build_bvh(m, o);
            // Rays at the triangles from 2^-50 to 2^50 only: beyond about 2^63 the products in the
            // triangle test's float edge functions overflow (the documented coordinate range).
            size_t bad = 0, hits = 0, rays = 0;
            TraceCounters c;
            for (int i = -200; i <= 200; i += 2) {
                ++rays;
                const float x = std::exp2(float(i) / 4.f);
                Ray r;
                r.origin = {x + 0.02f * x, 0.02f * x, -1.f};
                r.dir = {0, 0, 1};
                const Hit brute = drtest::brute_closest(m, r);
                const Hit h = trace_closest(bvh, m, r, c);
                hits += brute.found();
                bad += h.prim != brute.prim || h.t != brute.t ||
                       trace_any(bvh, m, r, c) != brute.found();
            }
            CHECK(hits == rays);
            CHECK(bad == 0);
        }
    }
    SECTION("unit triangles at x = 1.5^i") {
        std::vector<Aabb> boxes;
        for (int i = 0; i <= 215; ++i) {
            const float x = std::pow(1.5f, float(i));
            boxes.push_back(Aabb{{x, 0, 0}, {x * 1.0001f + 1.f, 1, 1}});
        }
        check_all_builds(boxes);
    }
}

TEST_CASE("build: extreme coordinates (subnormal and near the float maximum)", "[build]") {
    std::mt19937 rng(6);
    std::uniform_int_distribution<int> ui(0, 1000);
    SECTION("subnormal boxes") {
        std::vector<Aabb> boxes;
        const float tiny = std::numeric_limits<float>::denorm_min();
        for (int i = 0; i < 2000; ++i) {
            const glm::vec3 lo(float(ui(rng)) * tiny, float(ui(rng)) * tiny, float(ui(rng)) * tiny);
            boxes.push_back(Aabb{lo, lo + glm::vec3(float(ui(rng) % 4) * tiny)});
        }
        check_all_builds(boxes);
    }
    SECTION("boxes spanning most of the float range") {
        std::vector<Aabb> boxes;
        std::uniform_real_distribution<float> u(-3e38f, 3e38f);
        for (int i = 0; i < 2000; ++i) {
            const glm::vec3 p(u(rng), u(rng), u(rng));
            boxes.push_back(Aabb{p, glm::min(p + glm::vec3(1e37f), glm::vec3(3.4e38f))});
        }
        check_all_builds(boxes);
    }
}

TEST_CASE("build: 1.3 million triangles (icosphere level 8) validate", "[build]") {
    const TriangleMesh m = make_icosphere(8);
    REQUIRE(m.triangle_count() == 20u * 65536u);
    const std::vector<Aabb> boxes = triangle_boxes(m);
    BuildOptions sah;
    BuildOptions mid;
    mid.strategy = SplitStrategy::midpoint;
    mid.leaf_size = 8;
    for (const BuildOptions& o : {sah, mid}) {
        INFO(drtest::name_of(o));
        const Bvh bvh = build_bvh(boxes, o);
        const Shape s = check_structure(bvh, boxes.size(), o.leaf_size);
        const std::vector<std::string> problems = validate(bvh, boxes);
        INFO((problems.empty() ? std::string() : problems.front()));
        CHECK(problems.empty());
        CHECK(s.depth <= 64);
        CHECK(drtest::same_bits(bvh.bounds(), m.bounds()));
    }
}

TEST_CASE("build: deterministic, also across thread counts", "[build]") {
    // Above the builder's parallel grain, so the parallel paths run.
    const TriangleMesh m = make_triangle_soup(60000, 0.02f, 13);
    const std::vector<Aabb> boxes = triangle_boxes(m);
    for (const BuildOptions& o : drtest::option_sets({1, 4})) {
        INFO(drtest::name_of(o));
        const Bvh a = build_bvh(boxes, o);
        const Bvh b = build_bvh(boxes, o);
        Bvh serial;
        {
            tbb::global_control one(tbb::global_control::max_allowed_parallelism, 1);
            serial = build_bvh(boxes, o);
        }
        for (const Bvh* other : {&b, static_cast<const Bvh*>(&serial)}) {
            REQUIRE(a.nodes.size() == other->nodes.size());
            CHECK(std::memcmp(a.nodes.data(), other->nodes.data(), a.nodes.size() * sizeof(Node)) ==
                  0);
            CHECK(a.prims == other->prims);
        }
    }
}

TEST_CASE("build: a reused workspace and tree give the tree of a fresh build", "[build]") {
    // Sizes up and down, above and below the parallel grain, both builders: stale contents of
    // the workspace or of the tree must never leak into the next build.
    BuildWorkspace workspace;
    Bvh reused;
    for (const uint32_t count : {60000u, 7u, 20000u, 60000u, 1u}) {
        const TriangleMesh m = make_triangle_soup(count, 0.02f, count);
        for (const BuildOptions& o : drtest::option_sets({1, 4})) {
            INFO(count << " triangles, " << drtest::name_of(o));
            rebuild_bvh(reused, m, o, workspace);
            const Bvh fresh = build_bvh(m, o);
            REQUIRE(reused.nodes.size() == fresh.nodes.size());
            CHECK(std::memcmp(reused.nodes.data(), fresh.nodes.data(),
                              fresh.nodes.size() * sizeof(Node)) == 0);
            CHECK(reused.prims == fresh.prims);
        }
    }
    build_bvh(std::vector<Aabb>{}, BuildOptions{}, workspace, reused);
    CHECK(reused.empty());
    CHECK(reused.prims.empty());
}

TEST_CASE("build: options are checked", "[build]") {
    auto with = [](int leaf, int bins) {
        BuildOptions o;
        o.leaf_size = leaf;
        o.sah_bins = bins;
        return o;
    };
    CHECK_THROWS_AS(check_build_options(with(0, 16)), InputError);
    CHECK_THROWS_AS(check_build_options(with(-3, 16)), InputError);
    CHECK_THROWS_AS(check_build_options(with(256, 16)), InputError);
    CHECK_THROWS_AS(check_build_options(with(4, 1)), InputError);
    CHECK_THROWS_AS(check_build_options(with(4, 0)), InputError);
    CHECK_THROWS_AS(check_build_options(with(4, 257)), InputError);
    CHECK_NOTHROW(check_build_options(with(1, 2)));
    CHECK_NOTHROW(check_build_options(with(255, 256)));
    CHECK_THROWS_WITH(check_build_options(with(0, 16)), Catch::Contains("leaf"));
    CHECK_THROWS_WITH(check_build_options(with(4, 1)), Catch::Contains("bins"));
    // build_bvh checks too, even with primitives to build over.
    const std::vector<Aabb> boxes(3, Aabb{glm::vec3(0), glm::vec3(1)});
    CHECK_THROWS_AS(build_bvh(boxes, with(0, 16)), InputError);
    CHECK_THROWS_AS(build_bvh(boxes, with(4, 1)), InputError);
    CHECK(parse_split_strategy("sah") == SplitStrategy::sah);
    CHECK(parse_split_strategy("midpoint") == SplitStrategy::midpoint);
    CHECK_THROWS_AS(parse_split_strategy("foo"), InputError);
}

TEST_CASE("build: every bin count from 2 to 256 gives a valid tree", "[build]") {
    const TriangleMesh m = make_torus(1.f, 0.3f, 30, 15);
    const std::vector<Aabb> boxes = triangle_boxes(m);
    for (int bins : {2, 3, 10, 16, 64, 255, 256}) {
        BuildOptions o;
        o.sah_bins = bins;
        INFO(drtest::name_of(o));
        const Bvh bvh = build_bvh(boxes, o);
        check_structure(bvh, boxes.size(), o.leaf_size);
        CHECK(validate(bvh, boxes).empty());
    }
}

TEST_CASE("compute_metrics on hand-built trees", "[build]") {
    SECTION("a root over two leaves") {
        // Root [0,2]x[0,1]x[0,1] over leaves [0,1]^3 (1 prim) and [1,2]x[0,1]x[0,1] (2 prims).
        Bvh bvh;
        bvh.nodes = {Node{{0, 0, 0}, 1, {2, 1, 1}, 0}, Node{{0, 0, 0}, 0, {1, 1, 1}, 1},
                     Node{{1, 0, 0}, 1, {2, 1, 1}, 2}};
        bvh.prims = {0, 1, 2};
        const std::vector<Aabb> boxes = {Aabb{{0, 0, 0}, {1, 1, 1}}, Aabb{{1, 0, 0}, {2, 0.5f, 1}},
                                         Aabb{{1, 0.5f, 0}, {2, 1, 1}}};
        CHECK(validate(bvh, boxes).empty());
        const TreeMetrics m = compute_metrics(bvh);
        // Areas: root 2 (2 + 1 + 2) = 10, each leaf 6. Volumes 2, 1, 1.
        CHECK(m.sah_cost == Approx(1.0 + 0.6 * 1 + 0.6 * 2));
        CHECK(m.total_volume == Approx(4.0));
        CHECK(m.total_area == Approx(22.0));
        CHECK(m.depth == 2);
        CHECK(m.node_count == 3);
        CHECK(m.leaf_count == 2);
        CHECK(m.max_leaf_size == 2);
    }
    SECTION("a lone leaf") {
        Bvh bvh;
        bvh.nodes = {Node{{0, 0, 0}, 0, {1, 2, 3}, 5}};
        bvh.prims = {0, 1, 2, 3, 4};
        const TreeMetrics m = compute_metrics(bvh);
        CHECK(m.sah_cost == Approx(5.0));
        CHECK(m.total_volume == Approx(6.0));
        CHECK(m.total_area == Approx(22.0));
        CHECK(m.depth == 1);
        CHECK(m.leaf_count == 1);
        CHECK(m.max_leaf_size == 5);
    }
    SECTION("an unbalanced tree of depth 3") {
        // 0: [0,4]x[0,1]x[0,1] -> 1 (leaf [0,1]^3, 1 prim), 2: [1,4]x[0,1]x[0,1]
        // 2 -> 3 (leaf [1,2]x[0,1]x[0,1], 3 prims), 4 (leaf [2,4]x[0,1]x[0,1], 1 prim)
        Bvh bvh;
        bvh.nodes = {Node{{0, 0, 0}, 1, {4, 1, 1}, 0}, Node{{0, 0, 0}, 0, {1, 1, 1}, 1},
                     Node{{1, 0, 0}, 3, {4, 1, 1}, 0}, Node{{1, 0, 0}, 1, {2, 1, 1}, 3},
                     Node{{2, 0, 0}, 4, {4, 1, 1}, 1}};
        bvh.prims = {0, 1, 2, 3, 4};
        const TreeMetrics m = compute_metrics(bvh);
        // Areas: root 2 (4 + 1 + 4) = 18; [0,1]^3: 6; [1,4]: 14; [1,2]: 6; [2,4]: 10.
        const double root = 18;
        CHECK(m.sah_cost == Approx(1 + 6 / root * 1 + 14 / root + 6 / root * 3 + 10 / root * 1));
        CHECK(m.total_volume == Approx(4 + 1 + 3 + 1 + 2));
        CHECK(m.total_area == Approx(18 + 6 + 14 + 6 + 10));
        CHECK(m.depth == 3);
        CHECK(m.node_count == 5);
        CHECK(m.leaf_count == 3);
        CHECK(m.max_leaf_size == 3);
    }
}

TEST_CASE("compute_metrics agrees with a recomputation on built trees", "[build]") {
    const TriangleMesh m = make_icosphere(3);
    for (const BuildOptions& o : drtest::option_sets({1, 4, 8})) {
        INFO(drtest::name_of(o));
        const Bvh bvh = build_bvh(m, o);
        const TreeMetrics tm = compute_metrics(bvh);
        const double root = bvh.nodes[0].box().area();
        double sah = 0, area = 0, volume = 0;
        for (const Node& n : bvh.nodes) {
            const glm::dvec3 e = glm::dvec3(n.max) - glm::dvec3(n.min);
            const double a = 2 * (e.x * e.y + e.y * e.z + e.z * e.x);
            area += a;
            volume += e.x * e.y * e.z;
            sah += a / root * (n.count > 0 ? double(n.count) : 1.0);
        }
        CHECK(tm.sah_cost == Approx(sah).epsilon(1e-5));
        CHECK(tm.total_area == Approx(area).epsilon(1e-5));
        CHECK(tm.total_volume == Approx(volume).epsilon(1e-5));
        // Any of these trees is cheaper than testing every triangle.
        CHECK(tm.sah_cost < double(m.triangle_count()));
    }
}

namespace {

BuildOptions lbvh_options(int leaf_size) {
    BuildOptions o;
    o.strategy = SplitStrategy::lbvh;
    o.leaf_size = leaf_size;
    return o;
}

// The linear builder at several leaf sizes, each tree checked by the structural walk above and by
// the validator.
void check_lbvh_builds(const std::vector<Aabb>& boxes) {
    for (int leaf : {1, 2, 3, 8, 16}) {
        const BuildOptions o = lbvh_options(leaf);
        INFO(drtest::name_of(o) << ", " << boxes.size() << " primitives");
        const Bvh bvh = build_bvh(boxes, o);
        const Shape s = check_structure(bvh, boxes.size(), leaf);
        const std::vector<std::string> problems = validate(bvh, boxes);
        INFO((problems.empty() ? std::string() : problems.front()));
        CHECK(problems.empty());
        CHECK(s.depth <= uint32_t(kTraversalStack));
        CHECK(compute_metrics(bvh).depth == s.depth);
    }
}

bool same_tree(const Bvh& a, const Bvh& b) {
    return a.nodes.size() == b.nodes.size() && a.prims == b.prims &&
           std::memcmp(a.nodes.data(), b.nodes.data(), a.nodes.size() * sizeof(Node)) == 0;
}

// Clusters of tiny triangles around a few far-apart centres: most Morton bits go to the gaps.
std::vector<Aabb> clustered_boxes(uint32_t count, uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(-1.f, 1.f);
    std::vector<glm::vec3> centres;
    for (int k = 0; k < 5; ++k) centres.push_back(1000.f * glm::vec3(u(rng), u(rng), u(rng)));
    std::vector<Aabb> boxes;
    for (uint32_t i = 0; i < count; ++i) {
        const glm::vec3 p = centres[i % centres.size()] + 0.01f * glm::vec3(u(rng), u(rng), u(rng));
        boxes.push_back(Aabb{p, p + glm::vec3(0.001f)});
    }
    return boxes;
}

}  // namespace

TEST_CASE("lbvh: valid trees on random, clustered and degenerate input", "[lbvh]") {
    SECTION("a random triangle soup") {
        check_lbvh_builds(boxes_of(make_triangle_soup(20000, 0.02f, 21)));
    }
    SECTION("clustered triangles") {
        check_lbvh_builds(clustered_boxes(20000, 4));
    }
    SECTION("all centroids equal, the boxes of many sizes") {
        std::vector<Aabb> boxes;
        for (int i = 0; i < 5000; ++i) {
            const float r = 0.001f * float(1 + i % 97);
            boxes.push_back(Aabb{glm::vec3(0.5f - r), glm::vec3(0.5f + r)});
        }
        check_lbvh_builds(boxes);
    }
    SECTION("10000 copies of one triangle") {
        const TriangleMesh m =
            drtest::from_arrays({{0.1f, 0.2f, 0.3f}, {1.f, 0.2f, 0.3f}, {0.1f, 1.f, 0.5f}},
                                std::vector<glm::uvec3>(10000, glm::uvec3(0, 1, 2)));
        check_lbvh_builds(boxes_of(m));
    }
    SECTION("duplicates among distinct triangles") {
        std::vector<Aabb> boxes = boxes_of(make_triangle_soup(3000, 0.05f, 8));
        const size_t distinct = boxes.size();
        for (size_t i = 0; i < distinct; i += 3) boxes.push_back(boxes[i]);
        check_lbvh_builds(boxes);
    }
    SECTION("one and two primitives") {
        const std::vector<Aabb> one = {Aabb{{0, 0, 0}, {1, 1, 0}}};
        check_lbvh_builds(one);
        const Bvh bvh = build_bvh(one, lbvh_options(4));
        REQUIRE(bvh.nodes.size() == 1);
        CHECK(bvh.prims == std::vector<uint32_t>{0});
        CHECK(drtest::same_bits(bvh.bounds(), one[0]));
        const std::vector<Aabb> two = {Aabb{{5, 0, 0}, {6, 1, 0}}, Aabb{{0, 0, 0}, {1, 1, 0}}};
        check_lbvh_builds(two);
        CHECK(build_bvh(two, lbvh_options(1)).nodes.size() == 3);
        CHECK(build_bvh(two, lbvh_options(2)).nodes.size() == 1);
    }
    SECTION("no primitives") {
        const Bvh none = build_bvh(std::vector<Aabb>{}, lbvh_options(4));
        CHECK(none.empty());
        CHECK(none.prims.empty());
    }
    SECTION("subnormal boxes, and boxes spanning most of the float range") {
        std::mt19937 rng(6);
        std::uniform_int_distribution<int> ui(0, 1000);
        const float tiny = std::numeric_limits<float>::denorm_min();
        std::vector<Aabb> small, huge;
        for (int i = 0; i < 2000; ++i) {
            const glm::vec3 lo(float(ui(rng)) * tiny, float(ui(rng)) * tiny, float(ui(rng)) * tiny);
            small.push_back(Aabb{lo, lo + glm::vec3(float(ui(rng) % 4) * tiny)});
        }
        check_lbvh_builds(small);
        std::uniform_real_distribution<float> u(-3.4e38f, 3.4e38f);
        for (int i = 0; i < 2000; ++i) {
            const glm::vec3 p(u(rng), u(rng), u(rng));
            huge.push_back(Aabb{p, glm::min(p + glm::vec3(1e37f), glm::vec3(3.4e38f))});
        }
        huge.push_back(Aabb{glm::vec3(-3.4e38f), glm::vec3(3.4e38f)});
        check_lbvh_builds(huge);
    }
}

TEST_CASE("lbvh: the same tree for any thread count", "[lbvh]") {
    // Above the builder's parallel grain and several sort blocks, so the parallel paths run.
    const std::vector<Aabb> boxes = boxes_of(make_triangle_soup(150000, 0.01f, 17));
    for (int leaf : {1, 16}) {
        const BuildOptions o = lbvh_options(leaf);
        INFO(drtest::name_of(o));
        const Bvh reference = build_bvh(boxes, o);
        CHECK(validate(reference, boxes).empty());
        for (int threads : {1, 2, 4}) {
            INFO(threads << " threads");
            tbb::global_control limit(tbb::global_control::max_allowed_parallelism, threads);
            Bvh bvh;
            tbb::task_arena(threads).execute([&] { bvh = build_bvh(boxes, o); });
            CHECK(same_tree(bvh, reference));
        }
    }
}

TEST_CASE("lbvh: a reused workspace gives a fresh build's tree and allocates nothing new",
          "[lbvh]") {
    BuildWorkspace workspace;
    Bvh reused;
    for (const uint32_t count : {70000u, 7u, 20000u, 70000u, 1u}) {
        const TriangleMesh m = make_triangle_soup(count, 0.02f, count);
        INFO(count << " triangles");
        rebuild_bvh(reused, m, lbvh_options(4), workspace);
        CHECK(same_tree(reused, build_bvh(m, lbvh_options(4))));
    }
    const TriangleMesh m = make_triangle_soup(70000, 0.02f, 3);
    rebuild_bvh(reused, m, lbvh_options(16), workspace);
    const std::vector<const void*> before = {
        workspace.keys.data(),          workspace.key_swap.data(), workspace.digit_counts.data(),
        workspace.leaves_before.data(), reused.nodes.data(),       reused.prims.data()};
    rebuild_bvh(reused, m, lbvh_options(16), workspace);
    const std::vector<const void*> after = {
        workspace.keys.data(),          workspace.key_swap.data(), workspace.digit_counts.data(),
        workspace.leaves_before.data(), reused.nodes.data(),       reused.prims.data()};
    CHECK(before == after);
}

TEST_CASE("lbvh: closest and any hits equal brute force", "[lbvh]") {
    const TriangleMesh m = make_triangle_soup(4000, 0.05f, 29);
    const std::vector<Ray> rays = tracetest::awkward_rays(m, 3000, 7);
    const tracetest::BruteForce brute(m, rays);
    REQUIRE(brute.hits > 100);
    for (int leaf : {1, 4, 16}) {
        const BuildOptions o = lbvh_options(leaf);
        INFO(drtest::name_of(o));
        const Bvh bvh = build_bvh(m, o);
        CHECK(tracetest::compare_with_brute_force(bvh, m, rays, brute.closest, brute.any) == 0);
        const MeshTraceTree tree = make_trace_tree(bvh, m);
        CHECK(tracetest::compare_with_brute_force(tree, rays, brute.closest, brute.any) == 0);
    }
}

TEST_CASE("lbvh: SAH cost within 1.5 times the SAH builder's", "[lbvh]") {
    for (const TriangleMesh& m : {make_torus(1.f, 0.3f, 300, 100), make_icosphere(5),
                                  make_triangle_soup(50000, 0.02f, 5)}) {
        const std::vector<Aabb> boxes = boxes_of(m);
        const double sah = compute_metrics(build_bvh(boxes, BuildOptions{})).sah_cost;
        const double lbvh = compute_metrics(build_bvh(boxes, lbvh_options(16))).sah_cost;
        INFO(m.triangle_count() << " triangles: lbvh " << lbvh << ", sah " << sah);
        CHECK(lbvh <= 1.5 * sah);
    }
}

TEST_CASE("lbvh: the builder's name in options and sequence files", "[lbvh]") {
    CHECK(parse_split_strategy("lbvh") == SplitStrategy::lbvh);
    CHECK(std::string(to_string(SplitStrategy::lbvh)) == "lbvh");
    CHECK_THROWS_WITH(parse_split_strategy("LBVH"), Catch::Contains("LBVH"));
    drtest::TempDir dir;
    const std::string mesh = "[[meshes]]\nname = \"a\"\nbox = [1, 1, 1]\n";
    const Sequence seq =
        load_sequence(dir.write("good.toml", "[bvh]\nbuilder = \"lbvh\"\n" + mesh));
    CHECK(seq.settings.build.strategy == SplitStrategy::lbvh);
    const std::string bad = dir.write("bad.toml", "[bvh]\nbuilder = \"hlbvh\"\n" + mesh);
    CHECK_THROWS_AS(load_sequence(bad), InputError);
    CHECK_THROWS_WITH(load_sequence(bad),
                      Catch::Contains("bvh.builder") && Catch::Contains("hlbvh"));
}
