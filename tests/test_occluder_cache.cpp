// The occluder cache changes the work of shadow rays, never their answers.
#include <algorithm>
#include <array>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstring>
#include <numeric>

#include "trace_support.h"

using namespace dr;
using namespace tracetest;

TEST_CASE("an occluder cache changes the work of shadow rays, never their answers", "[traverse]") {
    TriangleMesh mesh = make_triangle_soup(4000, 0.06f, 7);
    const Bvh bvh = build_bvh(mesh);
    MeshTraceTree tree = make_trace_tree(bvh, mesh);
    const std::vector<Ray> rays = sun_rays(mesh, 60);
    const SimdIsa chosen = trace_isa();
    for (SimdIsa isa : kSimdIsas) {
        if (!cpu_supports(isa)) continue;
        set_trace_isa(isa);
        INFO("instruction set " << to_string(isa));
        TraceCounters plain, cached;
        OccluderCache cache;
        size_t blocked = 0, wrong = 0, stale = 0;
        for (const Ray& r : rays) {
            const bool expect = drtest::brute_any(mesh, r);
            blocked += expect;
            wrong += trace_any(tree, r, plain) != expect;
            wrong += trace_any(tree, r, cached, &cache) != expect;
            // The cache holds the leaf that blocked, of this tree, or nothing.
            stale += (cache.tree == tree.id) != expect;
        }
        CHECK(wrong == 0);
        CHECK(stale == 0);
        CHECK(blocked > rays.size() / 4);
        CHECK(blocked < rays.size());
        // Rays blocked by the leaf their neighbour met skip the walk from the root.
        CHECK(cached.box_tests < plain.box_tests);
    }
    set_trace_isa(chosen);

    SECTION("a leaf cached from another tree is not read") {
        BuildOptions other_options;
        other_options.leaf_size = 3;
        const MeshTraceTree other = make_trace_tree(build_bvh(mesh, other_options), mesh);
        REQUIRE(other.id != tree.id);
        REQUIRE(other.id != 0);
        size_t differ = 0;
        for (const Ray& r : rays) {
            OccluderCache foreign{other.id, 0, 3};
            TraceCounters with, without;
            const bool a = trace_any(tree, r, with, &foreign);
            const bool b = trace_any(tree, r, without);
            differ += a != b || with.box_tests != without.box_tests ||
                      with.tri_tests != without.tri_tests;
        }
        CHECK(differ == 0);
    }
    SECTION("a cache kept across a refit stays exact") {
        OccluderCache cache;
        for (const Ray& r : rays) {
            TraceCounters c;
            trace_any(tree, r, c, &cache);
        }
        const uint64_t id = tree.id;
        Bvh refit_bvh = bvh;
        sine_deform(mesh);
        refit_mesh_tree(refit_bvh, tree, mesh);
        CHECK(tree.id == id);
        size_t wrong = 0;
        for (const Ray& r : rays) {
            TraceCounters c;
            wrong += trace_any(tree, r, c, &cache) != drtest::brute_any(mesh, r);
        }
        CHECK(wrong == 0);
    }
}

// Every mesh of traverse_meshes, at rest and deformed, with its trace tree: f(case, pose, tree).
