// The triangle test itself, checked analytically and against brute force: barycentrics,
// degenerate triangles, watertightness on shared edges and vertices, tiny and huge triangles.
#include <algorithm>
#include <array>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstring>
#include <numeric>

#include "trace_support.h"

using namespace dr;
using namespace tracetest;

TEST_CASE("intersect_triangle: analytic t and barycentrics", "[traverse]") {
    SECTION("an exact dyadic case") {
        const glm::vec3 p0(0, 0, 2), p1(4, 0, 2), p2(0, 4, 2);
        Ray ray;
        ray.origin = {1, 1, 0};
        ray.dir = {0, 0, 1};
        TriangleHit h;
        REQUIRE(intersect_triangle(ShearedRay(ray), p0, p1, p2, ray.tmax, h));
        CHECK(h.t == 2.f);
        CHECK(h.u == 0.25f);
        CHECK(h.v == 0.25f);
        // Both windings are hit at the same place; the barycentrics follow the vertex order.
        REQUIRE(intersect_triangle(ShearedRay(ray), p0, p2, p1, ray.tmax, h));
        CHECK(h.t == 2.f);
        CHECK(h.u == 0.25f);
        CHECK(h.v == 0.25f);
        // Direction scaled by 4: t scales by 1/4.
        ray.dir = {0, 0, 4};
        REQUIRE(intersect_triangle(ShearedRay(ray), p0, p1, p2, ray.tmax, h));
        CHECK(h.t == 0.5f);
        // Pointing away: no hit. Aimed outside: no hit. tmax short: no hit.
        ray.dir = {0, 0, -1};
        CHECK_FALSE(intersect_triangle(ShearedRay(ray), p0, p1, p2, ray.tmax, h));
        ray.dir = {0, 0, 1};
        ray.origin = {3, 3, 0};
        CHECK_FALSE(intersect_triangle(ShearedRay(ray), p0, p1, p2, ray.tmax, h));
        ray.origin = {1, 1, 0};
        CHECK_FALSE(intersect_triangle(ShearedRay(ray), p0, p1, p2, 1.999f, h));
        CHECK(intersect_triangle(ShearedRay(ray), p0, p1, p2, 2.f, h));
        ray.tmin = 2.f;
        CHECK_FALSE(intersect_triangle(ShearedRay(ray), p0, p1, p2, 10.f, h));
    }
    SECTION("rays through the centroid of random triangles") {
        std::mt19937 rng(9);
        std::uniform_real_distribution<float> u(-2.f, 2.f), dist(0.5f, 5.f);
        int tested = 0;
        for (int i = 0; i < 2000; ++i) {
            const glm::vec3 p0(u(rng), u(rng), u(rng)), p1(u(rng), u(rng), u(rng)),
                p2(u(rng), u(rng), u(rng));
            const glm::vec3 n = glm::cross(p1 - p0, p2 - p0);
            const glm::vec3 d = drtest::random_unit(rng);
            // Keep triangles that are not slivers and rays that are not grazing.
            if (glm::length(n) < 0.5f || std::abs(glm::dot(glm::normalize(n), d)) < 0.2f) continue;
            ++tested;
            const glm::vec3 centroid = (p0 + p1 + p2) / 3.f;
            const float t0 = dist(rng);
            Ray ray;
            ray.dir = d;
            ray.origin = centroid - t0 * d;
            TriangleHit h;
            REQUIRE(intersect_triangle(ShearedRay(ray), p0, p1, p2, ray.tmax, h));
            CHECK(h.t == Approx(t0).epsilon(1e-4));
            CHECK(h.u == Approx(1.0 / 3.0).margin(1e-4));
            CHECK(h.v == Approx(1.0 / 3.0).margin(1e-4));
            // The barycentric point is the ray's point.
            const glm::vec3 on_tri = p0 + h.u * (p1 - p0) + h.v * (p2 - p0);
            const glm::vec3 on_ray = ray.origin + h.t * ray.dir;
            CHECK(glm::length(on_tri - on_ray) < 1e-4f);
        }
        CHECK(tested > 500);
    }
}

TEST_CASE("intersect_triangle: degenerate triangles are never hit (repeated vertices)",
          "[traverse]") {
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> u(-2.f, 2.f);
    size_t hits = 0, tested = 0;
    for (int i = 0; i < 4000; ++i) {
        const glm::vec3 a(u(rng), u(rng), u(rng)), b(u(rng), u(rng), u(rng));
        // Aimed at a point of the segment a-b (or at the point a itself).
        const glm::vec3 target = (i % 3 == 2) ? a : a + (0.5f * float(i % 2) + 0.25f) * (b - a);
        Ray ray;
        ray.origin = glm::vec3(u(rng), u(rng), u(rng)) * 3.f;
        ray.dir = target - ray.origin;
        const ShearedRay sr(ray);
        TriangleHit h;
        ++tested;
        hits += intersect_triangle(sr, a, a, a, ray.tmax, h);  // a point
        hits += intersect_triangle(sr, a, a, b, ray.tmax, h);  // a segment, in every order
        hits += intersect_triangle(sr, a, b, a, ray.tmax, h);
        hits += intersect_triangle(sr, b, a, a, ray.tmax, h);
        hits += intersect_triangle(sr, a, b, b, ray.tmax, h);
    }
    CHECK(tested == 4000);
    CHECK(hits == 0);
}

TEST_CASE("intersect_triangle: degenerate triangles are never hit (collinear vertices)",
          "[traverse]") {
    // Three distinct, exactly collinear vertices (dyadic coordinates, so c = a + 2 (b - a) holds
    // in float): the triangle has zero area, and the header promises such triangles are never
    // hit. The sheared 2D coordinates are rounded, so the edge functions need not sum to zero.
    std::mt19937 rng(4);
    std::uniform_int_distribution<int> ui(-64, 64);
    std::uniform_real_distribution<float> u(-2.f, 2.f);
    size_t hits = 0, tested = 0;
    for (int i = 0; i < 20000; ++i) {
        const glm::vec3 a(ui(rng) / 16.f, ui(rng) / 16.f, ui(rng) / 16.f);
        const glm::vec3 step(ui(rng) / 16.f, ui(rng) / 16.f, ui(rng) / 16.f);
        if (step == glm::vec3(0)) continue;
        const glm::vec3 b = a + step, c = a + 2.f * step;
        REQUIRE(glm::cross(b - a, c - a) == glm::vec3(0));  // exactly zero area
        Ray ray;
        ray.origin = glm::vec3(u(rng), u(rng), u(rng)) * 3.f;
        ray.dir = (a + 0.7f * step) - ray.origin;
        TriangleHit h;
        ++tested;
        const bool hit = intersect_triangle(ShearedRay(ray), a, b, c, ray.tmax, h);
        if (hit && hits < 3)
            FAIL_CHECK("degenerate triangle hit: a=("
                       << a.x << " " << a.y << " " << a.z << ") step=(" << step.x << " " << step.y
                       << " " << step.z << ") " << describe(ray) << " t=" << h.t);
        hits += hit;
    }
    CHECK(tested > 10000);
    CHECK(hits == 0);
}

TEST_CASE("watertight: rays at shared vertices and edge midpoints of a grid always hit",
          "[traverse]") {
    const uint32_t n = 24;
    std::mt19937 jitter_rng(17);
    std::uniform_real_distribution<float> jit(-0.02f, 0.02f);
    std::vector<float> heights((n + 1) * (n + 1));
    for (float& h : heights) h = jit(jitter_rng);
    struct Grid {
        std::string name;
        TriangleMesh mesh;
    };
    std::vector<Grid> grids;
    grids.push_back({"flat", drtest::make_grid(n, [](float, float) { return 0.f; })});
    grids.push_back({"tilted", drtest::make_grid(n, [](float x, float y) {
                         return 0.37f * x - 0.61f * y + 0.1f;
                     })});
    TriangleMesh bumpy = drtest::make_grid(n, [](float, float) { return 0.f; });
    for (size_t i = 0; i < bumpy.rest.size(); ++i) bumpy.rest[i].z = heights[i];
    bumpy.current = bumpy.rest;
    grids.push_back({"jittered", bumpy});

    for (const Grid& g : grids) {
        const TriangleMesh& mesh = g.mesh;
        // Targets: interior vertices (shared by six triangles) and midpoints of interior edges.
        std::vector<glm::vec3> targets;
        auto vid = [&](uint32_t i, uint32_t j) { return j * (n + 1) + i; };
        for (uint32_t j = 1; j < n; ++j)
            for (uint32_t i = 1; i < n; ++i) targets.push_back(mesh.current[vid(i, j)]);
        for (uint32_t j = 0; j < n; ++j)
            for (uint32_t i = 0; i < n; ++i) {
                const glm::vec3 a = mesh.current[vid(i, j)];
                if (j > 0) targets.push_back(0.5f * (a + mesh.current[vid(i + 1, j)]));
                if (i > 0) targets.push_back(0.5f * (a + mesh.current[vid(i, j + 1)]));
                targets.push_back(0.5f * (a + mesh.current[vid(i + 1, j + 1)]));  // diagonal
            }
        std::vector<BuildOptions> options = drtest::option_sets({1, 4});
        std::vector<Bvh> trees;
        for (const BuildOptions& o : options) trees.push_back(build_bvh(mesh, o));
        std::mt19937 rng(23);
        std::uniform_real_distribution<float> u(-1.f, 1.f);
        size_t misses = 0, rays = 0;
        TraceCounters c;
        for (const glm::vec3& target : targets) {
            for (int k = 0; k < 6; ++k) {
                Ray r;
                if (k == 0) {
                    // Straight down, zero components of both signs.
                    r.origin = target + glm::vec3(0, 0, 2);
                    r.dir = glm::vec3((rng() & 1) ? -0.f : 0.f, (rng() & 1) ? -0.f : 0.f, -1.f);
                } else {
                    // From above or below, at any angle steeper than 45 degrees.
                    const float side = (k % 2) ? 1.f : -1.f;
                    r.origin = target + glm::vec3(u(rng), u(rng), side * (1.f + std::abs(u(rng))));
                    r.dir = target - r.origin;
                }
                ++rays;
                bool ok = drtest::brute_closest(mesh, r).found() && drtest::brute_any(mesh, r);
                for (const Bvh& bvh : trees)
                    ok = ok && trace_closest(bvh, mesh, r, c).found() && trace_any(bvh, mesh, r, c);
                if (!ok && misses < 5)
                    FAIL_CHECK(g.name << " grid: a ray fell through: " << describe(r));
                misses += !ok;
            }
        }
        INFO(g.name << " grid, " << rays << " rays");
        CHECK(rays > 3000);
        CHECK(misses == 0);
    }
}

TEST_CASE("watertight: rays at the vertices and edge midpoints of a closed torus always hit",
          "[traverse]") {
    const float R = 1.f, r0 = 0.4f;
    const TriangleMesh mesh = make_torus(R, r0, 48, 24);
    const Bvh bvh = build_bvh(mesh);
    std::mt19937 rng(31);
    std::uniform_real_distribution<float> u(-0.1f, 0.1f);
    size_t misses = 0, rays = 0;
    TraceCounters c;
    for (const glm::uvec3& t : mesh.indices) {
        const glm::vec3 a = mesh.current[t.x], b = mesh.current[t.y];
        for (const glm::vec3& target : {a, 0.5f * (a + b)}) {
            // Outward normal of the ideal torus at the target; the ray comes in along it.
            const glm::vec3 ring = R * glm::normalize(glm::vec3(target.x, 0.f, target.z));
            const glm::vec3 normal = glm::normalize(target - ring);
            Ray ray;
            ray.origin = target + 0.8f * normal + glm::vec3(u(rng), u(rng), u(rng));
            ray.dir = target - ray.origin;
            ++rays;
            const bool ok = trace_closest(bvh, mesh, ray, c).found() &&
                            trace_any(bvh, mesh, ray, c) &&
                            drtest::brute_closest(mesh, ray).found();
            if (!ok && misses < 5) FAIL_CHECK("a ray fell through the torus: " << describe(ray));
            misses += !ok;
        }
    }
    CHECK(rays == 2 * mesh.triangle_count());
    CHECK(misses == 0);
}

TEST_CASE("intersect_triangle: tiny and huge triangles are hit at a finite t, only where they are",
          "[traverse]") {
    // Triangles of size ~1e-21 at ~1e-20 from the origin, traced by a ray at unit distance. The
    // edge functions (products of 2D coordinates, ~1e-41) are subnormal in float: det is tiny,
    // 1 / det overflows, and the test reports t = +inf, which tmax = inf accepts. Expected: the
    // true t (1) and barycentrics in [0, 1], or at worst a miss, but never a hit at infinity.
    SECTION("a ray straight through a tiny triangle") {
        const glm::vec3 a(1e-20f, 0, 0), b(1.1e-20f, 0, 0), c(1e-20f, 1e-21f, 0);
        Ray ray;
        ray.origin = {1.02e-20f, 2e-23f, -1.f};
        ray.dir = {0, 0, 1};
        TriangleHit h{0, 0, 0};
        const bool hit = intersect_triangle(ShearedRay(ray), a, b, c, ray.tmax, h);
        INFO("hit " << hit << " t " << h.t << " u " << h.u << " v " << h.v);
        CHECK((!hit || std::isfinite(h.t)));
        CHECK(hit);
        CHECK(h.t == Approx(1.f));
        // With a finite tmax the hit at t = 1 must still be found.
        CHECK(intersect_triangle(ShearedRay(ray), a, b, c, 10.f, h));
    }
    SECTION("a ray far outside a tiny triangle") {
        // The triangle spans x in [2^-85, 2^-84.9], the ray passes at x = 2^-63: 2^22 of the
        // triangle's sizes away, outside even its box.
        const float x = std::exp2(-337.f / 4.f), s = 0.1f * x;
        const glm::vec3 a(x, 0, 0), b(x + s, 0, 0), c(x, s, s);
        const float rx = std::exp2(-250.f / 4.f);
        Ray ray;
        ray.origin = {rx + 0.02f * rx, 0.02f * rx, -1.f};
        ray.dir = {0, 0, 1};
        TriangleHit h{0, 0, 0};
        const bool hit = intersect_triangle(ShearedRay(ray), a, b, c, ray.tmax, h);
        INFO("hit " << hit << " t " << h.t << " u " << h.u << " v " << h.v);
        CHECK_FALSE(hit);
    }
    SECTION("a huge triangle is hit through its middle") {
        // The other end of the float range: edge functions ~1e38 overflow to inf, inf - inf is
        // NaN, and the ray straight through the middle of the triangle misses it.
        const float S = 1e19f;
        const glm::vec3 a(-S, -S, 0), b(S, -S, 0), c(0, S, 0);
        Ray ray;
        ray.origin = {0, 0, -1};
        ray.dir = {0, 0, 1};
        TriangleHit h{0, 0, 0};
        CHECK(intersect_triangle(ShearedRay(ray), a, b, c, ray.tmax, h));
        CHECK(h.t == 1.f);
    }
    SECTION("a tree and brute force agree on a soup scaled down to 1e-20") {
        // Spurious hits outside a triangle's box are found by brute force but never by a tree,
        // which culls by boxes: the two disagree.
        TriangleMesh m = make_triangle_soup(400, 0.05f, 21);
        for (glm::vec3& p : m.rest) p *= 1e-20f;
        m.current = m.rest;
        const Bvh bvh = build_bvh(m);
        std::mt19937 rng(2);
        std::uniform_real_distribution<float> u(0.f, 1e-20f);
        size_t bad = 0, infinite = 0;
        TraceCounters cn;
        for (int i = 0; i < 2000; ++i) {
            Ray r;
            r.origin = {u(rng), u(rng), -1.f};
            r.dir = {0, 0, 1};
            const Hit brute = drtest::brute_closest(m, r);
            infinite += brute.found() && !std::isfinite(brute.t);
            bad += !same_hit(trace_closest(bvh, m, r, cn), brute);
        }
        CHECK(infinite == 0);
        CHECK(bad == 0);
    }
}
