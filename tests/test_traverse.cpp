// Traversal agrees exactly (primitive id and t) with brute force over every triangle, for every
// builder, leaf size, fresh and refit trees, awkward rays and every instruction set; ties go to
// the lower id whatever the tree.
#include <algorithm>
#include <array>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstring>
#include <numeric>

#include "trace_support.h"

using namespace dr;
using namespace tracetest;

TEST_CASE("closest and any hit equal brute force on thousands of awkward rays", "[traverse]") {
    // Leaves of 20 take three packets: AVX-512's 16-lane steps test two packets and then one.
    std::vector<BuildOptions> options = drtest::option_sets({1, 2, 4, 8, 20});
    BuildOptions few_bins;
    few_bins.sah_bins = 2;
    options.push_back(few_bins);
    uint32_t seed = 100;
    for (Case& cs : traverse_meshes()) {
        for (int pose = 0; pose < 2; ++pose) {
            TriangleMesh& mesh = cs.mesh;
            mesh.current = mesh.rest;
            std::vector<Bvh> rest_trees;
            std::vector<MeshTraceTree> rest_trace_trees;
            for (const BuildOptions& o : options) {
                rest_trees.push_back(build_bvh(mesh, o));
                rest_trace_trees.push_back(make_trace_tree(rest_trees.back(), mesh));
            }
            if (pose == 1) sine_deform(mesh);
            const std::vector<Ray> rays = awkward_rays(mesh, 3000, seed++);
            const BruteForce brute(mesh, rays);
            const std::vector<Hit>& expect = brute.closest;
            const std::vector<uint8_t>& expect_any = brute.any;
            const size_t hits = brute.hits;
            // Any hit is exactly "closest hit found something".
            for (size_t i = 0; i < rays.size(); ++i)
                REQUIRE(bool(expect_any[i]) == expect[i].found());
            // The ray set is not degenerate: plenty of hits and plenty of misses.
            CHECK(hits > rays.size() / 5);
            CHECK(hits < rays.size());
            for (size_t k = 0; k < options.size(); ++k) {
                INFO(cs.name << (pose ? ", deformed" : ", rest") << ", "
                             << drtest::name_of(options[k]));
                {
                    INFO("fresh tree");
                    const Bvh bvh = build_bvh(mesh, options[k]);
                    CHECK(compare_with_brute_force(bvh, mesh, rays, expect, expect_any) == 0);
                    INFO("its wide trace tree");
                    CHECK(compare_with_brute_force(make_trace_tree(bvh, mesh), rays, expect,
                                                   expect_any) == 0);
                }
                if (pose == 1) {
                    INFO("tree built at rest, refit");
                    Bvh bvh = rest_trees[k];
                    refit(bvh, mesh);
                    CHECK(compare_with_brute_force(bvh, mesh, rays, expect, expect_any) == 0);
                    INFO("its wide trace tree, collapsed at rest and refit with the tree");
                    Bvh with_trace = rest_trees[k];
                    MeshTraceTree tree = rest_trace_trees[k];
                    refit_mesh_tree(with_trace, tree, mesh);
                    CHECK(drtest::same_bits(with_trace, bvh));
                    CHECK(compare_with_brute_force(tree, rays, expect, expect_any) == 0);
                }
            }
        }
    }
}

TEST_CASE("a hit at exactly tmax counts, one ulp less does not, and tmin is exclusive",
          "[traverse]") {
    TriangleMesh mesh = make_icosphere(3);
    std::mt19937 rng(42);
    std::vector<Ray> rays;
    for (int i = 0; i < 300; ++i) {
        Ray r;
        r.origin = 3.f * drtest::random_unit(rng);
        r.dir = 0.5f * drtest::random_unit(rng) - r.origin;
        rays.push_back(r);
    }
    for (const BuildOptions& o : drtest::option_sets({1, 4})) {
        INFO(drtest::name_of(o));
        const Bvh bvh = build_bvh(mesh, o);
        size_t bad = 0, tested = 0;
        TraceCounters c;
        for (Ray r : rays) {
            const Hit full = drtest::brute_closest(mesh, r);
            if (!full.found()) continue;
            ++tested;
            r.tmax = full.t;  // t <= tmax: still the same hit
            const Hit at = trace_closest(bvh, mesh, r, c);
            bad += !same_hit(at, full) || !trace_any(bvh, mesh, r, c);
            r.tmax = std::nextafter(full.t, 0.f);  // just short of it
            const Hit before = trace_closest(bvh, mesh, r, c);
            bad += !same_hit(before, drtest::brute_closest(mesh, r));
            bad += before.found() && !(before.t < full.t);
            bad += before.found() && before.prim == full.prim;
            bad += trace_any(bvh, mesh, r, c) != drtest::brute_any(mesh, r);
            // tmin = the hit distance excludes that hit.
            r.tmax = std::numeric_limits<float>::infinity();
            r.tmin = full.t;
            const Hit after = trace_closest(bvh, mesh, r, c);
            bad += !same_hit(after, drtest::brute_closest(mesh, r));
            bad += after.found() && !(after.t > full.t);
        }
        CHECK(tested > 100);
        CHECK(bad == 0);
    }
}

TEST_CASE("ties: of two coincident triangles the lower id wins, for every tree", "[traverse]") {
    SECTION("two triangles alone") {
        // The same triangle twice; ids 0 and 1, in both vertex orders of the second copy.
        for (int flip = 0; flip < 2; ++flip) {
            TriangleMesh m =
                drtest::from_arrays({{0, 0, 1}, {1, 0, 1}, {0, 1, 1}}, {{0, 1, 2}, {0, 1, 2}});
            if (flip) m.indices[0] = {1, 2, 0};
            for (const BuildOptions& o : drtest::option_sets({1, 2, 4})) {
                INFO(drtest::name_of(o) << " flip " << flip);
                const Bvh bvh = build_bvh(m, o);
                Ray r;
                r.origin = {0.25f, 0.25f, 0.f};
                r.dir = {0, 0, 1};
                TraceCounters c;
                const Hit h = trace_closest(bvh, m, r, c);
                const Hit brute = drtest::brute_closest(m, r);
                CHECK(h.prim == brute.prim);
                CHECK(h.t == brute.t);
                if (!flip) CHECK(h.prim == 0u);
            }
        }
    }
    SECTION("a grid overlaid by a shuffled copy of itself") {
        // Ids 0..T-1: the grid's triangles in a random order; ids T..2T-1: the same triangles in
        // grid order. Grid triangle j is thus both perm_id[j] and T + j, at exactly the same t.
        const uint32_t n = 16;
        const TriangleMesh grid =
            drtest::make_grid(n, [](float x, float y) { return 0.25f * x + 0.125f * y; });
        const uint32_t T = uint32_t(grid.triangle_count());
        std::vector<uint32_t> order(T);
        std::iota(order.begin(), order.end(), 0u);
        std::shuffle(order.begin(), order.end(), std::mt19937(8));
        TriangleMesh mesh = grid;
        mesh.indices.clear();
        std::vector<uint32_t> perm_id(T);
        for (uint32_t k = 0; k < T; ++k) {
            mesh.indices.push_back(grid.indices[order[k]]);
            perm_id[order[k]] = k;
        }
        for (uint32_t j = 0; j < T; ++j) mesh.indices.push_back(grid.indices[j]);
        std::vector<BuildOptions> options = drtest::option_sets({1, 2, 3, 4, 8});
        std::mt19937 rng(12);
        std::uniform_real_distribution<float> u01(0.f, 1.f), u(-0.5f, 0.5f);
        for (const BuildOptions& o : options) {
            INFO(drtest::name_of(o));
            const Bvh bvh = build_bvh(mesh, o);
            size_t bad = 0;
            TraceCounters c;
            for (uint32_t j = 0; j < T; ++j) {
                // Aimed at an interior point of grid triangle j, from above at some angle.
                const glm::uvec3 t = grid.indices[j];
                float a, b;
                do a = 0.05f + 0.9f * u01(rng), b = 0.05f + 0.9f * u01(rng);
                while (a + b > 0.95f);
                const glm::vec3 p = grid.current[t.x] +
                                    a * (grid.current[t.y] - grid.current[t.x]) +
                                    b * (grid.current[t.z] - grid.current[t.x]);
                Ray r;
                r.origin = p + glm::vec3(u(rng), u(rng), 1.f);
                r.dir = p - r.origin;
                const Hit h = trace_closest(bvh, mesh, r, c);
                const Hit brute = drtest::brute_closest(mesh, r);
                if (!same_hit(h, brute) || brute.prim != perm_id[j]) {
                    if (bad < 5)
                        FAIL_CHECK("grid triangle " << j << " (ids " << perm_id[j] << " and "
                                                    << T + j << "): " << describe(r)
                                                    << "\n  tree:  " << describe(h)
                                                    << "\n  brute: " << describe(brute));
                    ++bad;
                }
            }
            CHECK(bad == 0);
        }
    }
}

TEST_CASE("ties: coincident triangles in an axis-aligned plane among clutter", "[traverse]") {
    // Flat leaf boxes whose entry distance is computed by the slab test and whose triangles' t
    // is computed by the sheared test: the two roundings differ, and a subtree holding the
    // lower id must not be culled when its entry rounds just past the best t.
    size_t bad = 0, total = 0;
    for (uint32_t seed = 0; seed < 3; ++seed) {
        std::mt19937 rng(seed);
        const float z0 = 0.3f + 0.1f * float(seed);
        const TriangleMesh grid = drtest::make_grid(12, [&](float, float) { return z0; });
        const TriangleMesh soup = make_triangle_soup(300, 0.1f, seed);
        std::vector<glm::vec3> v = grid.rest;
        const uint32_t off = uint32_t(v.size());
        for (const glm::vec3& p : soup.rest)
            v.push_back(p * glm::vec3(1, 1, 0.05f) + glm::vec3(0, 0, z0 - 0.08f));
        std::vector<glm::uvec3> f;
        for (const glm::uvec3& t : grid.indices) f.push_back(t);
        for (const glm::uvec3& t : grid.indices) f.push_back(t);
        for (const glm::uvec3& t : soup.indices) f.push_back(t + glm::uvec3(off));
        std::shuffle(f.begin(), f.end(), rng);
        const TriangleMesh mesh = drtest::from_arrays(v, f);
        std::uniform_real_distribution<float> u(0.f, 1.f);
        std::vector<Ray> rays;
        for (int i = 0; i < 1000; ++i) {
            Ray r;
            r.origin = {2 * u(rng) - 0.5f, 2 * u(rng) - 0.5f, z0 + 0.5f + u(rng)};
            r.dir = glm::vec3(u(rng), u(rng), z0) - r.origin;
            rays.push_back(r);
        }
        std::vector<Hit> expect;
        for (const Ray& r : rays) expect.push_back(drtest::brute_closest(mesh, r));
        for (const BuildOptions& o : drtest::option_sets({1, 2, 3, 4, 8})) {
            const Bvh bvh = build_bvh(mesh, o);
            TraceCounters c;
            for (size_t i = 0; i < rays.size(); ++i) {
                ++total;
                const Hit h = trace_closest(bvh, mesh, rays[i], c);
                if (!same_hit(h, expect[i])) {
                    if (bad < 5)
                        FAIL_CHECK(drtest::name_of(o)
                                   << ": " << describe(rays[i]) << "\n  tree:  " << describe(h)
                                   << "\n  brute: " << describe(expect[i]));
                    ++bad;
                }
            }
        }
    }
    CHECK(total == 30000);
    CHECK(bad == 0);
}

TEST_CASE("simd: names parse, and only an instruction set this CPU runs can be chosen",
          "[traverse]") {
    CHECK(parse_simd_isa("sse2") == SimdIsa::sse2);
    CHECK(parse_simd_isa("avx2") == SimdIsa::avx2);
    CHECK(parse_simd_isa("avx512") == SimdIsa::avx512);
    CHECK(parse_simd_isa("auto") == best_simd_isa());
    CHECK_FALSE(parse_simd_isa("avx").has_value());
    CHECK_FALSE(parse_simd_isa("AVX2").has_value());
    CHECK_FALSE(parse_simd_isa("").has_value());
    const SimdIsa chosen = trace_isa();
    CHECK(chosen == best_simd_isa());  // nothing in the tests changes it for good
    CHECK_NOTHROW(set_trace_isa(SimdIsa::sse2));
    CHECK(trace_isa() == SimdIsa::sse2);
    for (SimdIsa isa : {SimdIsa::avx2, SimdIsa::avx512}) {
        INFO(to_string(isa));
        if (cpu_supports(isa))
            CHECK_NOTHROW(set_trace_isa(isa));
        else
            CHECK_THROWS_AS(set_trace_isa(isa), std::invalid_argument);
    }
    // Each instruction set includes the one before: the best is the last this CPU runs.
    CHECK_FALSE((cpu_supports(SimdIsa::avx512) && !cpu_supports(SimdIsa::avx2)));
    set_trace_isa(chosen);
}

// Shadow rays start on the surface, so their own triangle, and the far side of the mesh, lie on
// their line behind the origin: the packet test drops those lanes as misses when tmin >= 0
// (trace/kernel/triangle_filter.h), and must keep them when a negative tmin lets hits behind count.

TEST_CASE("rays leaving a surface: hits behind the origin count exactly when tmin allows them",
          "[traverse]") {
    TriangleMesh mesh = make_icosphere(4);
    sine_deform(mesh);
    const Bvh bvh = build_bvh(mesh);
    const MeshTraceTree tree = make_trace_tree(bvh, mesh);
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> unit(0.f, 1.f);
    for (float tmin : {0.f, 1e-6f, -0.5f, -std::numeric_limits<float>::infinity()}) {
        INFO("tmin " << tmin);
        std::vector<Ray> rays;
        for (uint32_t t = 0; t < mesh.triangle_count(); t += 3) {
            const glm::uvec3 i = mesh.indices[t];
            const glm::vec3 p0 = mesh.current[i.x], p1 = mesh.current[i.y], p2 = mesh.current[i.z];
            const glm::vec3 n = glm::normalize(glm::cross(p1 - p0, p2 - p0));
            float b1 = unit(rng), b2 = unit(rng);
            if (b1 + b2 > 1.f) b1 = 1.f - b1, b2 = 1.f - b2;
            Ray r;
            // On the triangle, or just off it to either side, as shadow rays start.
            const float offset = (int(t / 3) % 3 - 1) * 1e-4f;
            r.origin = p0 + b1 * (p1 - p0) + b2 * (p2 - p0) + offset * n;
            glm::vec3 d = drtest::random_unit(rng);
            r.dir = glm::dot(d, n) < 0.f ? -d : d;  // away from the surface
            r.tmin = tmin;
            rays.push_back(r);
        }
        const BruteForce brute(mesh, rays);
        const size_t hits = brute.hits;
        // With hits behind allowed nearly every ray hits (its own triangle, or the sphere's far
        // side); with tmin >= 0 some still do (the deformed sphere is not convex).
        if (tmin < 0.f)
            CHECK(hits > rays.size() * 9 / 10);
        else
            CHECK(hits > 0);
        CHECK(compare_with_brute_force(tree, rays, brute.closest, brute.any) == 0);
    }
}
