// Traversal agrees exactly (primitive id and t) with brute force over every triangle, for every
// builder, leaf size, fresh and refit trees and awkward rays; and the triangle test itself is
// checked analytically: barycentrics, degenerate triangles, watertightness, ties.
#include <algorithm>
#include <array>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstring>
#include <numeric>

#include "bvh/ray_packet.h"
#include "test_support.h"

using namespace dr;

namespace {

std::string describe(const Ray& r) {
    std::ostringstream s;
    s.precision(9);
    s << "ray o=(" << r.origin.x << " " << r.origin.y << " " << r.origin.z << ") d=(" << r.dir.x
      << " " << r.dir.y << " " << r.dir.z << ") tmin=" << r.tmin << " tmax=" << r.tmax;
    return s.str();
}

std::string describe(const Hit& h) {
    std::ostringstream s;
    s.precision(9);
    if (h.found())
        s << "prim " << h.prim << " t " << h.t << " u " << h.u << " v " << h.v;
    else
        s << "miss (t " << h.t << ")";
    return s.str();
}

bool same_hit(const Hit& a, const Hit& b) {
    if (a.prim != b.prim) return false;
    if (!a.found()) return std::isinf(a.t) && std::isinf(b.t);
    // Exact: the same triangle test ran on the same triangle.
    return std::memcmp(&a.t, &b.t, sizeof(float)) == 0 && a.u == b.u && a.v == b.v;
}

// Randomly -0.0 or +0.0.
float signed_zero(std::mt19937& rng) {
    return (rng() & 1) ? -0.f : 0.f;
}

// Thousands of rays of every awkward kind aimed at (and around) `mesh`.
std::vector<Ray> awkward_rays(const TriangleMesh& mesh, uint32_t count, uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u01(0.f, 1.f);
    const Aabb box = mesh.bounds();
    const glm::vec3 c = box.center(), e = glm::max(box.extent(), glm::vec3(1e-3f));
    const float radius = glm::length(e);
    auto in_box = [&](float grow) {
        return c + (glm::vec3(u01(rng), u01(rng), u01(rng)) - 0.5f) * e * grow;
    };
    auto point_on_triangle = [&](uint32_t tri) {
        const glm::uvec3 t = mesh.indices[tri];
        float a = u01(rng), b = u01(rng);
        if (a + b > 1.f) a = 1.f - a, b = 1.f - b;
        return mesh.current[t.x] + a * (mesh.current[t.y] - mesh.current[t.x]) +
               b * (mesh.current[t.z] - mesh.current[t.x]);
    };
    auto random_tri = [&] { return uint32_t(rng() % mesh.triangle_count()); };
    std::vector<Ray> rays;
    rays.reserve(count);
    for (uint32_t i = 0; i < count; ++i) {
        Ray r;
        switch (i % 10) {
            case 0:  // anywhere, including inside the mesh's and the nodes' boxes
                r.origin = in_box(1.5f);
                r.dir = drtest::random_unit(rng);
                break;
            case 1: {  // from outside, aimed at a point of some triangle
                r.origin = c + radius * drtest::random_unit(rng);
                r.dir = point_on_triangle(random_tri()) - r.origin;
                break;
            }
            case 2: {  // axis-parallel, zero components of either sign
                const int axis = int(rng() % 3);
                r.origin = in_box(1.2f);
                r.dir = glm::vec3(signed_zero(rng), signed_zero(rng), signed_zero(rng));
                r.dir[axis] = (rng() & 1) ? 1.f : -1.f;
                break;
            }
            case 3: {  // one zero component, aimed roughly at the mesh
                r.origin = in_box(2.f);
                r.dir = point_on_triangle(random_tri()) - r.origin;
                r.dir[rng() % 3] = signed_zero(rng);
                if (r.dir == glm::vec3(0)) r.dir = {1, 0, 0};
                break;
            }
            case 4: {  // origin exactly on a face of a triangle's box or of the mesh's box
                const Aabb b = (rng() & 3) ? mesh.triangle_bounds(random_tri()) : box;
                const int axis = int(rng() % 3);
                for (int k = 0; k < 3; ++k)
                    r.origin[k] = b.min[k] + u01(rng) * (b.max[k] - b.min[k]);
                r.origin[axis] = (rng() & 1) ? b.min[axis] : b.max[axis];
                r.dir = drtest::random_unit(rng);
                if (rng() & 1) r.dir[axis] = signed_zero(rng);  // along the face
                if (r.dir == glm::vec3(0)) r.dir[(axis + 1) % 3] = 1.f;
                break;
            }
            case 5: {  // along a mesh edge (grazing)
                const glm::uvec3 t = mesh.indices[random_tri()];
                const glm::vec3 a = mesh.current[t[rng() % 3]], b = mesh.current[t[rng() % 3]];
                if (a == b) {
                    r.origin = in_box(1.5f);
                    r.dir = drtest::random_unit(rng);
                    break;
                }
                r.dir = b - a;
                r.origin = a - (0.25f + u01(rng)) * r.dir;
                break;
            }
            case 6: {  // through a vertex or an edge midpoint
                const glm::uvec3 t = mesh.indices[random_tri()];
                const glm::vec3 a = mesh.current[t[rng() % 3]], b = mesh.current[t[rng() % 3]];
                r.origin = c + radius * drtest::random_unit(rng);
                r.dir = ((rng() & 1) ? a : 0.5f * (a + b)) - r.origin;
                break;
            }
            case 7: {  // in the plane of a triangle, from outside it
                const glm::uvec3 t = mesh.indices[random_tri()];
                const glm::vec3 a = mesh.current[t.x], b = mesh.current[t.y],
                                cc = mesh.current[t.z];
                r.origin = a - (0.5f + u01(rng)) * (b - a);
                r.dir = (u01(rng) * b + (1.f - u01(rng)) * cc) - r.origin;
                if (r.dir == glm::vec3(0)) r.dir = {0, 1, 0};
                break;
            }
            case 8: {  // finite tmax
                r.origin = c + radius * drtest::random_unit(rng);
                r.dir = glm::normalize(point_on_triangle(random_tri()) - r.origin);
                r.tmax = 2.f * radius * u01(rng);
                break;
            }
            default: {  // tmin > 0 starting outside, so near hits are skipped
                r.origin = c + radius * drtest::random_unit(rng);
                r.dir = glm::normalize(in_box(1.f) - r.origin);
                r.tmin = radius * u01(rng);
                break;
            }
        }
        if (r.dir == glm::vec3(0)) r.dir = {0, 0, 1};
        rays.push_back(r);
    }
    return rays;
}

struct Case {
    std::string name;
    TriangleMesh mesh;
};

std::vector<Case> traverse_meshes() {
    std::vector<Case> out;
    out.push_back({"icosphere(3)", make_icosphere(3)});
    out.push_back({"torus 32x16", make_torus(1.f, 0.3f, 32, 16)});
    out.push_back({"box", make_box(2.f, 1.f, 0.5f)});
    out.push_back({"soup 1500", make_triangle_soup(1500, 0.08f, 3)});
    out.push_back({"flat grid 20x20", drtest::make_grid(20, [](float, float) { return 0.f; })});
    return out;
}

void sine_deform(TriangleMesh& m) {
    for (size_t i = 0; i < m.rest.size(); ++i) {
        const glm::vec3 p = m.rest[i];
        m.current[i] = {p.x, p.y + 0.3f * std::sin(4.f * p.x + 3.f * p.z),
                        p.z * (1.f + 0.3f * std::cos(2.f * p.y))};
    }
}

// Brute force's answers for every ray: the oracle of the comparisons below.
struct BruteForce {
    std::vector<Hit> closest;
    std::vector<uint8_t> any;
    size_t hits = 0;
    BruteForce(const TriangleMesh& mesh, const std::vector<Ray>& rays)
        : closest(rays.size()), any(rays.size()) {
        for (size_t i = 0; i < rays.size(); ++i) {
            closest[i] = drtest::brute_closest(mesh, rays[i]);
            any[i] = drtest::brute_any(mesh, rays[i]);
            hits += closest[i].found();
        }
    }
};

// Compares a tree (binary, or the wide trace tree) with brute force on every ray; returns the
// number of disagreements.
template <class Closest, class Any>
size_t compare_tracer_with_brute_force(Closest&& closest, Any&& any_hit,
                                       const std::vector<Ray>& rays, const std::vector<Hit>& expect,
                                       const std::vector<uint8_t>& expect_any,
                                       TraceCounters& counters) {
    size_t bad = 0;
    for (size_t i = 0; i < rays.size(); ++i) {
        const Hit h = closest(rays[i], counters);
        const bool any = any_hit(rays[i], counters);
        if (!same_hit(h, expect[i]) || any != bool(expect_any[i])) {
            if (bad < 5)
                FAIL_CHECK("ray " << i << ": " << describe(rays[i]) << "\n  tree:  " << describe(h)
                                  << " any " << any << "\n  brute: " << describe(expect[i])
                                  << " any " << int(expect_any[i]));
            ++bad;
        }
    }
    return bad;
}

size_t compare_with_brute_force(const Bvh& bvh, const TriangleMesh& mesh,
                                const std::vector<Ray>& rays, const std::vector<Hit>& expect,
                                const std::vector<uint8_t>& expect_any) {
    TraceCounters counters;
    return compare_tracer_with_brute_force(
        [&](const Ray& r, TraceCounters& c) { return trace_closest(bvh, mesh, r, c); },
        [&](const Ray& r, TraceCounters& c) { return trace_any(bvh, mesh, r, c); }, rays, expect,
        expect_any, counters);
}

// The trace tree with every instruction set this CPU runs (simd_isa.h): each must agree with
// brute force, and all must do the same work, box for box and triangle for triangle.
size_t compare_with_brute_force(const MeshTraceTree& tree, const std::vector<Ray>& rays,
                                const std::vector<Hit>& expect,
                                const std::vector<uint8_t>& expect_any) {
    const SimdIsa chosen = trace_isa();
    size_t bad = 0;
    std::vector<std::pair<SimdIsa, TraceCounters>> work;
    for (SimdIsa isa : kSimdIsas) {
        if (!cpu_supports(isa)) continue;
        set_trace_isa(isa);
        INFO("instruction set " << to_string(isa));
        TraceCounters total;
        bad += compare_tracer_with_brute_force(
            [&](const Ray& r, TraceCounters& c) { return trace_closest(tree, r, c); },
            [&](const Ray& r, TraceCounters& c) { return trace_any(tree, r, c); }, rays, expect,
            expect_any, total);
        work.emplace_back(isa, total);
    }
    // Any hit again with one occluder cache carried from ray to ray: the same answers.
    for (SimdIsa isa : kSimdIsas) {
        if (!cpu_supports(isa)) continue;
        set_trace_isa(isa);
        INFO("instruction set " << to_string(isa) << ", with an occluder cache");
        OccluderCache cache;
        size_t wrong = 0;
        for (size_t i = 0; i < rays.size(); ++i) {
            TraceCounters c;
            wrong += trace_any(tree, rays[i], c, &cache) != bool(expect_any[i]);
        }
        CHECK(wrong == 0);
        bad += wrong;
    }
    set_trace_isa(chosen);
    for (const auto& [isa, total] : work) {
        INFO(to_string(isa) << " against " << to_string(work[0].first));
        CHECK(total.box_tests == work[0].second.box_tests);
        CHECK(total.tri_tests == work[0].second.tri_tests);
    }
    return bad;
}

}  // namespace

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
// (triangle_packet.h), and must keep them when a negative tmin lets hits behind count.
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

// Shadow-like rays: a row-major grid of origins in the plane y = 0 of a triangle soup, all
// towards one sun, so that neighbouring rays tend to be blocked by the same leaf.
std::vector<Ray> sun_rays(const TriangleMesh& mesh, int side) {
    const Aabb box = mesh.bounds();
    std::vector<Ray> rays;
    for (int j = 0; j < side; ++j)
        for (int i = 0; i < side; ++i) {
            Ray r;
            r.origin = {box.min.x + box.extent().x * (float(i) + 0.5f) / float(side), 0.f,
                        box.min.z + box.extent().z * (float(j) + 0.5f) / float(side)};
            r.dir = glm::normalize(glm::vec3(0.3f, 1.f, 0.2f));
            rays.push_back(r);
        }
    return rays;
}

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
template <class F>
void for_each_trace_tree(F&& f) {
    for (Case& cs : traverse_meshes())
        for (int pose = 0; pose < 2; ++pose) {
            if (pose == 1) sine_deform(cs.mesh);
            const MeshTraceTree tree = make_trace_tree(build_bvh(cs.mesh), cs.mesh);
            f(cs, pose, tree);
        }
}

// Packets of a camera's rays: eight neighbouring pixels of a row share the eye. The rows and
// columns cross the image's centre lines, so some packets mix direction signs (and go one by one).
std::vector<Ray> camera_rays(const TriangleMesh& mesh, int side, glm::vec3 offset) {
    const Aabb box = mesh.bounds();
    const glm::vec3 eye = box.center() + offset * glm::length(box.extent());
    const glm::vec3 forward = glm::normalize(box.center() - eye);
    const glm::vec3 right = glm::normalize(glm::cross(forward, glm::vec3(0.1f, 1.f, 0.2f)));
    const glm::vec3 up = glm::cross(right, forward);
    std::vector<Ray> rays;
    for (int y = 0; y < side; ++y)
        for (int x = 0; x < side; ++x) {
            const float sx = (2.f * (float(x) + 0.5f) / float(side) - 1.f) * 0.6f;
            const float sy = (2.f * (float(y) + 0.5f) / float(side) - 1.f) * 0.6f;
            Ray r;
            r.origin = eye;
            r.dir = glm::normalize(forward + sx * right + sy * up);
            rays.push_back(r);
        }
    return rays;
}

// Packets whose rays differ in tmin and tmax: some end before the mesh, some at a hit, and the
// leftover lanes of a short last packet.
std::vector<Ray> with_varied_ranges(std::vector<Ray> rays, const TriangleMesh& mesh) {
    const float size = glm::length(mesh.bounds().extent());
    for (size_t i = 0; i < rays.size(); ++i) {
        if (i % 3 == 1) rays[i].tmax = size * (0.5f + 0.1f * float(i % 7));
        if (i % 5 == 2) rays[i].tmin = size * 0.05f * float(i % 4);
        if (i % 11 == 4) rays[i].tmax = drtest::brute_closest(mesh, rays[i]).t;  // ends on the hit
    }
    return rays;
}

TEST_CASE("a packet of rays gets, ray by ray, what single rays and brute force get", "[traverse]") {
    const SimdIsa chosen = trace_isa();
    for_each_trace_tree([&](const Case& cs, int pose, const MeshTraceTree& tree) {
        std::vector<Ray> rays = camera_rays(cs.mesh, 40, {0.2f, 0.3f, 1.1f});
        for (const Ray& r : camera_rays(cs.mesh, 24, {-0.7f, -0.4f, 0.5f})) rays.push_back(r);
        // A packet with a zero direction component goes one by one.
        for (Ray r : camera_rays(cs.mesh, 8, {0.f, 0.f, 1.5f})) {
            if (rays.size() % 2) r.dir.x = 0.f;
            rays.push_back(r);
        }
        rays = with_varied_ranges(rays, cs.mesh);
        rays.resize(rays.size() - 3);  // a short last packet
        for (SimdIsa isa : kSimdIsas) {
            if (!cpu_supports(isa)) continue;
            set_trace_isa(isa);
            INFO(cs.name << (pose ? ", deformed" : ", rest") << ", " << to_string(isa));
            std::vector<Hit> packed(rays.size());
            TraceCounters pc, sc;
            const int together =
                trace_closest_packet(tree, rays.data(), int(rays.size()), packed.data(), pc);
            size_t differ = 0, wrong = 0;
            for (size_t i = 0; i < rays.size(); ++i) {
                const Hit single = trace_closest(tree, rays[i], sc);
                const Hit& p = packed[i];
                differ += !(std::memcmp(&single, &p, sizeof(Hit)) == 0);
                const Hit brute = drtest::brute_closest(cs.mesh, rays[i]);
                wrong += brute.prim != p.prim || (brute.found() && brute.t != p.t);
            }
            CHECK(differ == 0);
            CHECK(wrong == 0);
            // AVX2 and AVX-512 walk most camera packets together, SSE2 none.
            if (isa != SimdIsa::sse2)
                CHECK(together > int(rays.size()) / 2);
            else
                CHECK(together == 0);
            // Rays from different origins never walk together, and get the same answers.
            const std::vector<Ray> apart = sun_rays(cs.mesh, 8);
            std::vector<Hit> hits(apart.size());
            CHECK(trace_closest_packet(tree, apart.data(), int(apart.size()), hits.data(), pc) ==
                  0);
            for (size_t i = 0; i < apart.size(); ++i) {
                const Hit single = trace_closest(tree, apart[i], sc);
                CHECK(std::memcmp(&single, &hits[i], sizeof(Hit)) == 0);
            }
        }
    });
    set_trace_isa(chosen);
}

// The normal a hit reports is the mesh's own, bit for bit: the shadow ray a renderer sets up from
// it is then the one it would set up from the mesh. A miss leaves the normal as it was.
TEST_CASE(
    "a hit reports its triangle's geometric normal as the mesh gives it, single and in packets",
    "[traverse]") {
    const SimdIsa chosen = trace_isa();
    const glm::vec3 untouched(7.f, -3.f, 5.f);
    for_each_trace_tree([&](const Case& cs, int pose, const MeshTraceTree& tree) {
        std::vector<Ray> rays = camera_rays(cs.mesh, 32, {0.2f, 0.3f, 1.1f});
        for (const Ray& r : sun_rays(cs.mesh, 8)) rays.push_back(r);
        for (SimdIsa isa : kSimdIsas) {
            if (!cpu_supports(isa)) continue;
            set_trace_isa(isa);
            INFO(cs.name << (pose ? ", deformed" : ", rest") << ", " << to_string(isa));
            std::vector<Hit> packed(rays.size());
            std::vector<glm::vec3> packed_normals(rays.size(), untouched);
            TraceCounters c;
            trace_closest_packet(tree, rays.data(), int(rays.size()), packed.data(), c,
                                 packed_normals.data());
            size_t hits = 0, misses = 0, wrong = 0;
            for (size_t i = 0; i < rays.size(); ++i) {
                glm::vec3 normal = untouched;
                const Hit h = trace_closest(tree, rays[i], c, &normal);
                REQUIRE(h.prim == packed[i].prim);
                if (!h.found()) {
                    ++misses;
                    wrong += normal != untouched || packed_normals[i] != untouched;
                    continue;
                }
                ++hits;
                const glm::uvec3 t = cs.mesh.indices[h.prim];
                const glm::vec3 p0 = cs.mesh.current[t.x];
                const glm::vec3 expected =
                    glm::cross(cs.mesh.current[t.y] - p0, cs.mesh.current[t.z] - p0);
                wrong += std::memcmp(&normal, &expected, sizeof expected) != 0 ||
                         std::memcmp(&packed_normals[i], &expected, sizeof expected) != 0;
            }
            CHECK(hits > 100);
            CHECK(misses > 0);
            CHECK(wrong == 0);
        }
    });
    set_trace_isa(chosen);
}

TEST_CASE("a packet counts, per ray, the boxes and triangles that ray was tested against",
          "[traverse]") {
    const TriangleMesh mesh = make_torus(1.f, 0.3f, 24, 12);
    const MeshTraceTree tree = make_trace_tree(build_bvh(mesh), mesh);
    const std::vector<Ray> rays = camera_rays(mesh, 16, {0.3f, 0.5f, 1.2f});
    const SimdIsa chosen = trace_isa();
    for (SimdIsa isa : kSimdIsas) {
        if (!cpu_supports(isa)) continue;
        set_trace_isa(isa);
        INFO(to_string(isa));
        // A packet of one ray is that ray's walk: the same counts as trace_closest.
        TraceCounters alone, single;
        for (const Ray& r : rays) {
            Hit h;
            trace_closest_packet(tree, &r, 1, &h, alone);
            trace_closest(tree, r, single);
        }
        CHECK(alone.box_tests == single.box_tests);
        CHECK(alone.tri_tests == single.tri_tests);
        // A packet that misses the root box counts each ray's root test, nothing more.
        std::vector<Ray> away(8, rays[0]);
        for (Ray& r : away) r.dir = -glm::normalize(mesh.bounds().center() - r.origin);
        std::vector<Hit> hits(8);
        TraceCounters missed;
        trace_closest_packet(tree, away.data(), 8, hits.data(), missed);
        CHECK(missed.box_tests == 8);
        CHECK(missed.tri_tests == 0);
        for (const Hit& h : hits) CHECK_FALSE(h.found());
    }
    set_trace_isa(chosen);
}

// Shadow rays in packets of eight from points close together inside one triangle (a row of
// pixels on a surface), towards one sun, or towards slightly different directions; some packets
// spread too far, or straddle an axis, to walk together.
std::vector<Ray> shadow_packets(const TriangleMesh& mesh, int packets, uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> unit(0.f, 1.f);
    const float diagonal = glm::length(mesh.bounds().extent());
    std::vector<Ray> rays;
    for (int k = 0; k < packets; ++k) {
        const glm::uvec3 t = mesh.indices[rng() % mesh.triangle_count()];
        const glm::vec3 p0 = mesh.current[t.x], p1 = mesh.current[t.y], p2 = mesh.current[t.z];
        glm::vec3 n = glm::cross(p1 - p0, p2 - p0);
        n = glm::length(n) > 0 ? glm::normalize(n) : glm::vec3(0, 1, 0);
        const glm::vec3 sun = glm::normalize(glm::vec3(0.3f, 1.f, 0.2f + 0.1f * float(k % 3)));
        const float spread = k % 7 == 6 ? 0.2f : 0.01f;  // every seventh too far apart
        for (int i = 0; i < kRaysPerPacket; ++i) {
            const float u = 0.3f + 0.01f * unit(rng), v = 0.3f + 0.01f * unit(rng);
            Ray r;
            r.origin = p0 + u * (p1 - p0) + v * (p2 - p0) + n * (1e-4f * diagonal) +
                       spread * diagonal * glm::vec3(unit(rng), unit(rng), unit(rng)) * 0.1f;
            r.dir = k % 5 == 4 ? glm::normalize(sun + 0.05f * glm::vec3(unit(rng) - 0.5f)) : sun;
            if (k % 11 == 10 && i % 2) r.dir.x = -r.dir.x;  // mixed signs: one by one
            if (k % 4 == 3) r.tmax = diagonal * 0.05f * float(1 + i);
            rays.push_back(r);
        }
    }
    return rays;
}

TEST_CASE("a packet of shadow rays is blocked, ray by ray, where single rays and brute force are",
          "[traverse]") {
    const SimdIsa chosen = trace_isa();
    for_each_trace_tree([&](const Case& cs, int pose, const MeshTraceTree& tree) {
        std::vector<Ray> rays = shadow_packets(cs.mesh, 60, 5 + uint32_t(pose));
        const size_t shadow = rays.size();
        // A camera's rays as any-hit queries: one origin.
        for (const Ray& r : camera_rays(cs.mesh, 16, {0.2f, 0.3f, 1.1f})) rays.push_back(r);
        for (SimdIsa isa : kSimdIsas) {
            if (!cpu_supports(isa)) continue;
            set_trace_isa(isa);
            INFO(cs.name << (pose ? ", deformed" : ", rest") << ", " << to_string(isa));
            for (bool with_cache : {false, true}) {
                INFO((with_cache ? "with an occluder cache" : "without a cache"));
                OccluderCache cache;
                int together = 0;
                size_t wrong = 0, stale = 0;
                for (size_t at = 0; at < rays.size(); at += kRaysPerPacket) {
                    const int n = int(std::min<size_t>(kRaysPerPacket, rays.size() - at));
                    bool blocked[kRaysPerPacket];
                    TraceCounters work[kRaysPerPacket];
                    const int walked = any_hit_packet(tree, &rays[at], n, blocked, work,
                                                      with_cache ? &cache : nullptr);
                    if (at < shadow) together += walked;
                    for (int i = 0; i < n; ++i) {
                        TraceCounters c;
                        const bool single = trace_any(tree, rays[at + i], c);
                        wrong += single != blocked[i];
                        wrong += drtest::brute_any(cs.mesh, rays[at + i]) != blocked[i];
                    }
                    // A blocked last ray leaves the cache holding a leaf of this tree.
                    if (with_cache && blocked[n - 1]) stale += cache.tree != tree.id;
                }
                CHECK(wrong == 0);
                CHECK(stale == 0);
                // AVX2 and AVX-512 walk most shadow packets together (not those spread too far or
                // mixing signs), SSE2 none.
                INFO(together << " of " << shadow << " shadow rays together");
                if (isa != SimdIsa::sse2)
                    CHECK(together > int(shadow) * 3 / 4);
                else
                    CHECK(together == 0);
            }
        }
    });
    set_trace_isa(chosen);
}

// The frustum test's one promise: it admits every slot that some ray of the packet enters by its
// own slab test. Boxes are placed to graze the rays: a corner or a face exactly where one ray
// passes, at random distances, with packets of one origin and of spread origins.
// Also that it admits no unused slot (the empty box): the packet walks loop over its bits alone.
TEST_CASE("a packet's frustum test admits every slot that one of its rays enters", "[traverse]") {
    if (!cpu_supports(SimdIsa::avx2)) return;
    std::mt19937 rng(17);
    std::uniform_real_distribution<float> unit(0.f, 1.f);
    MeshTraceTree tree;  // only its root box matters: how far apart origins may lie
    tree.wide.root_box = Aabb{glm::vec3(-100), glm::vec3(100)};
    size_t entered = 0, missed_by_frustum = 0, packets = 0, unused = 0, unused_admitted = 0;
    for (int k = 0; k < 3000; ++k) {
        Ray rays[kRaysPerPacket];
        const glm::vec3 base =
            glm::normalize(glm::vec3(unit(rng) + 0.1f, unit(rng) + 0.1f, -(unit(rng) + 0.1f)));
        const glm::vec3 eye(unit(rng), unit(rng), unit(rng));
        const float spread = k % 2 ? 0.f : 0.5f * unit(rng);
        for (Ray& r : rays) {
            r.origin = eye + spread * glm::vec3(unit(rng), unit(rng), unit(rng));
            r.dir = glm::normalize(base + 0.2f * glm::vec3(unit(rng), unit(rng), -unit(rng)));
            r.tmin = k % 3 == 0 ? 0.5f * unit(rng) : 0.f;
            r.tmax = k % 5 == 0 ? 2.f + 5.f * unit(rng) : std::numeric_limits<float>::infinity();
        }
        detail::PacketSetup setup;
        detail::PacketRays packet;
        const auto tmax_of = [&rays](int i) { return rays[i].tmax; };
        if (!detail::set_up_boxes(tree, rays, kRaysPerPacket, tmax_of, setup, packet)) continue;
        ++packets;
        WideNode node;
        Node boxes[kWidth];
        for (int s = 0; s < kWidth; ++s) {
            const Ray& r = rays[rng() % kRaysPerPacket];
            const glm::vec3 q = r.origin + (0.1f + 6.f * unit(rng)) * r.dir;
            const glm::vec3 size(unit(rng), unit(rng), unit(rng));
            Aabb box;
            switch (s % 4) {
                case 0:
                    box = {q, q + size};
                    break;  // a corner on the ray
                case 1:
                    box = {q - size, q};
                    break;  // the opposite corner
                case 2:
                    box = {q - size * glm::vec3(1, 0, 1), q + size * glm::vec3(0, 1, 0)};
                    break;
                default:
                    box = {q - 0.01f * size, q + 0.01f * size};
                    break;  // a small box around
            }
            set_slot_box(node, s, box);
            node.first[s] = 1;
            node.count[s] = 1;
            boxes[s] = Node{box.min, 0, box.max, 1};
        }
        const int in_use = k % 4 == 0 ? 1 + int(rng() % (kWidth - 1)) : kWidth;
        for (int s = in_use; s < kWidth; ++s) {
            set_slot_box(node, s, Aabb{});
            node.first[s] = node.count[s] = 0;
            boxes[s] = Node{Aabb{}.min, 0, Aabb{}.max, 0};
        }
        float tmax_hi = 0;
        for (const Ray& r : rays) tmax_hi = std::max(tmax_hi, r.tmax);
        const int frustum = detail::frustum_slots(node, packet, tmax_hi);
        unused += size_t(kWidth - in_use);
        unused_admitted += size_t(__builtin_popcount(unsigned(frustum) >> in_use));
        for (int s = 0; s < kWidth; ++s)
            for (const Ray& r : rays) {
                float entry;
                if (!slab_test(boxes[s], BoxRay(r), r.tmax, entry)) continue;
                ++entered;
                missed_by_frustum += !(frustum >> s & 1);
            }
    }
    CHECK(packets > 2000);
    CHECK(entered > 10000);
    CHECK(missed_by_frustum == 0);
    CHECK(unused > 1000);
    CHECK(unused_admitted == 0);
}

// Any hit's walk tells the leaf test which leaves the ray enters beyond tmin (kEntersAhead in
// wide.h), so that it skips the part of the packet test for triangles behind the origin there.
// Both instruction sets must mark exactly the slots whose entry by the scalar slab test lies
// beyond tmin, and never a node's slot (whose count must stay 0 to mean a node).
TEST_CASE("any hit marks the leaves a ray enters beyond its start, in both instruction sets",
          "[traverse]") {
    std::mt19937 rng(23);
    std::uniform_real_distribution<float> unit(0.f, 1.f);
    size_t ahead = 0, around = 0, wrong = 0;
    for (int k = 0; k < 2000; ++k) {
        Ray r;
        r.origin = glm::vec3(unit(rng), unit(rng), unit(rng));
        r.dir = drtest::random_unit(rng);
        r.tmin = k % 3 == 0 ? 0.3f * unit(rng) : 0.f;
        const BoxRay br(r);
        WideNode node;
        Node boxes[kWidth];
        for (int s = 0; s < kWidth; ++s) {
            // Boxes around the origin, ahead along the ray, and behind it.
            const float along = s % 3 == 0 ? 0.f : (s % 3 == 1 ? 2.f : -2.f) * unit(rng);
            const glm::vec3 c = r.origin + along * r.dir;
            const glm::vec3 half = 0.05f + 0.5f * glm::vec3(unit(rng), unit(rng), unit(rng));
            const Aabb box{c - half, c + half};
            set_slot_box(node, s, box);
            node.first[s] = 0;
            node.count[s] = uint32_t(s % 2);  // leaves and nodes
            boxes[s] = Node{box.min, 0, box.max, 1};
        }
        auto check = [&](int hit, int marks) {
            for (int s = 0; s < kWidth; ++s) {
                float entry;
                const bool enters = slab_test(boxes[s], br, r.tmax, entry);
                wrong += enters != bool(hit >> s & 1);
                if (!enters) continue;
                const bool beyond = entry > r.tmin;
                (beyond ? ahead : around) += 1;
                const uint32_t count = detail::mark_entered_ahead(node.count[s], marks >> s);
                wrong += (count & ~detail::kEntersAhead) != node.count[s];
                wrong += bool(count & detail::kEntersAhead) != (beyond && node.count[s] != 0);
            }
        };
        int marks = 0;
        const int sse = detail::Sse2Slots::test<false>(node, detail::Sse2Slots::ray(br), r.tmax,
                                                       nullptr, &marks);
        check(sse, marks);
        if (cpu_supports(SimdIsa::avx2)) {
            const int avx = detail::Avx2Slots::test<false>(node, detail::Avx2Slots::ray(br), r.tmax,
                                                           nullptr, &marks);
            check(avx, marks);
        }
    }
    CHECK(ahead > 2000);
    CHECK(around > 2000);
    CHECK(wrong == 0);
}

// Any hit's walk hands the leaf test the same leaves in the same order, each with the same mark,
// in every instruction set: the AVX-512 walk pushes a node's slots by a compressed store, the
// others one by one, and a wrong order or mark there changes no answer (the mark only lets the
// packet test skip work), so only this test sees it. The marks must also be those of the scalar
// slab test on the leaf's box: entered beyond tmin.
TEST_CASE(
    "any hit's walk visits the same leaves, in the same order and marks, in every "
    "instruction set",
    "[traverse]") {
    const TriangleMesh mesh = make_triangle_soup(4000, 0.06f, 7);
    const MeshTraceTree tree = make_trace_tree(build_bvh(mesh), mesh);
    std::vector<Node> leaf_box(mesh.triangle_count() + 1);
    for (const WideNode& n : tree.wide.nodes)
        for (int s = 0; s < kWidth; ++s)
            if (n.count[s] > 0)
                leaf_box.at(n.first[s]) = Node{{n.lo[0][s], n.lo[1][s], n.lo[2][s]},
                                               0,
                                               {n.hi[0][s], n.hi[1][s], n.hi[2][s]},
                                               n.count[s]};
    std::vector<Ray> rays = sun_rays(mesh, 40);
    for (size_t i = 0; i < rays.size(); i += 3) rays[i].tmin = 0.05f;
    using Visits = std::vector<std::pair<uint32_t, uint32_t>>;  // (first, marked count)
    auto visits = [&](const Ray& ray) {
        Visits seen;
        const BoxRay br(ray);
        float root_entry;
        TraceCounters counters;
        if (!detail::enter_root(tree.wide, br, ray.tmax, root_entry, counters)) return seen;
        // Never blocked, so that the walk visits every leaf the ray enters.
        auto record = [&](auto) {
            return [&](uint32_t first, uint32_t marked) {
                seen.emplace_back(first, marked);
                return false;
            };
        };
        detail::walk<detail::Query::any>(tree.wide, br, root_entry, ray.tmax, record,
                                         detail::leaf_memory_of(tree), counters);
        return seen;
    };
    const SimdIsa chosen = trace_isa();
    std::vector<Visits> first_isa;
    size_t isas = 0, leaves = 0, marked = 0, wrong_mark = 0, differ = 0;
    for (SimdIsa isa : kSimdIsas) {
        if (!cpu_supports(isa)) continue;
        set_trace_isa(isa);
        ++isas;
        for (size_t i = 0; i < rays.size(); ++i) {
            const Visits seen = visits(rays[i]);
            const BoxRay br(rays[i]);
            for (const auto& [first, count] : seen) {
                float entry;
                const Node& box = leaf_box.at(first);
                const bool enters = slab_test(box, br, rays[i].tmax, entry);
                const bool ahead = enters && entry > rays[i].tmin;
                wrong_mark += !enters || (count & ~detail::kEntersAhead) != box.count ||
                              bool(count & detail::kEntersAhead) != ahead;
                marked += ahead;
            }
            leaves += seen.size();
            if (isas == 1)
                first_isa.push_back(seen);
            else
                differ += seen != first_isa[i];
        }
    }
    set_trace_isa(chosen);
    INFO(isas << " instruction sets, " << leaves << " leaf visits, " << marked << " marked");
    CHECK(wrong_mark == 0);
    CHECK(differ == 0);
    // Leaves entered ahead and leaves around the origin, thousands of each.
    CHECK(marked > 5000);
    CHECK(leaves - marked > 2000);
}

namespace {

// The scalar watertight test's three float edge functions (Woop, Benthin and Wald: the triangle
// sheared into the ray's frame), re-derived here as the oracle of the packet filter.
std::array<float, 3> edge_functions(const ShearedRay& r, const glm::vec3& p0, const glm::vec3& p1,
                                    const glm::vec3& p2) {
    auto sheared = [&](const glm::vec3& p) {
        const glm::vec3 d = p - r.origin;
        return glm::vec2(d[r.kx] - r.sx * d[r.kz], d[r.ky] - r.sy * d[r.kz]);
    };
    const glm::vec2 a = sheared(p0), b = sheared(p1), c = sheared(p2);
    return {c.x * b.y - c.y * b.x, a.x * c.y - a.y * c.x, b.x * a.y - b.y * a.x};
}

// Whether all three are non-zero and of mixed sign: the only lanes the packet filter may drop for
// PacketFilter::line, and the ones it must drop.
bool line_misses(const std::array<float, 3>& e) {
    const bool none_zero = e[0] != 0.f && e[1] != 0.f && e[2] != 0.f;
    const bool any_neg = e[0] < 0.f || e[1] < 0.f || e[2] < 0.f;
    return none_zero && any_neg && (e[0] > 0.f || e[1] > 0.f || e[2] > 0.f);
}

// Whether one is exactly zero and the other two of opposite signs: the line meets an edge's
// extension outside the triangle, which the filter must keep (the scalar test decides it in
// double).
bool zero_and_mixed(const std::array<float, 3>& e) {
    for (int k = 0; k < 3; ++k)
        if (e[k] == 0.f && e[(k + 1) % 3] * e[(k + 2) % 3] < 0.f) return true;
    return false;
}

template <PacketFilter Filter, class Lanes>
[[gnu::always_inline]] inline int kept_in(const TrianglePacket* p, int lane, uint32_t left,
                                          const ShearedRay& sr, int valid) {
    const PacketRay<Lanes> pr(sr);
    return candidate_lanes<Filter, Lanes>(Lanes::rows(p, lane, left), pr, valid);
}
template <PacketFilter Filter = PacketFilter::line>
int kept_sse2(const TrianglePacket* p, int lane, uint32_t left, const ShearedRay& sr, int valid) {
    return kept_in<Filter, SseLanes>(p, lane, left, sr, valid);
}
template <PacketFilter Filter = PacketFilter::line>
DR_TARGET_AVX2 int kept_avx2(const TrianglePacket* p, int lane, uint32_t left, const ShearedRay& sr,
                             int valid) {
    return kept_in<Filter, AvxLanes>(p, lane, left, sr, valid);
}
template <PacketFilter Filter = PacketFilter::line>
DR_TARGET_AVX512 int kept_avx512(const TrianglePacket* p, int lane, uint32_t left,
                                 const ShearedRay& sr, int valid) {
    return kept_in<Filter, Avx512Lanes>(p, lane, left, sr, valid);
}

// The lanes of 16 triangles that `Filter` keeps, at each width the CPU runs, or -1 when the
// widths disagree.
template <PacketFilter Filter>
int kept_at_every_width(const TrianglePacket (&packets)[2], const ShearedRay& sr) {
    int sse = 0;
    for (int lane = 0; lane < 16; lane += 4)
        sse |= kept_sse2<Filter>(&packets[lane / 8], lane % 8, 16 - lane, sr, 0xf) << lane;
    if (cpu_supports(SimdIsa::avx2)) {
        const int avx = kept_avx2<Filter>(&packets[0], 0, 16, sr, 0xff) |
                        kept_avx2<Filter>(&packets[1], 0, 8, sr, 0xff) << 8;
        if (avx != sse) return -1;
    }
    if (cpu_supports(SimdIsa::avx512) && kept_avx512<Filter>(packets, 0, 16, sr, 0xffff) != sse)
        return -1;
    return sse;
}

}  // namespace

// The packet test at every width drops exactly the lanes the oracle names, no fewer: a filter
// that kept more would still give every right answer (the scalar test decides what it keeps), so
// only this test sees it. Triangles on an integer grid met by rays along the axes through grid
// and half-grid points make edge functions of exactly zero, beside random ones.
TEST_CASE("the packet filter drops exactly the lanes whose line misses, at every width",
          "[traverse]") {
    std::mt19937 rng(23);
    std::uniform_int_distribution<int> grid(0, 3);
    std::uniform_real_distribution<float> u11(-1.f, 1.f);
    size_t wrong = 0, dropped = 0, kept = 0, zero_mixed = 0;
    for (int round = 0; round < 400; ++round) {
        const bool on_grid = round % 2 == 0;
        glm::vec3 v[16][3];
        TrianglePacket packets[2] = {};
        for (int t = 0; t < 16; ++t) {
            for (glm::vec3& p : v[t])
                p = on_grid ? glm::vec3(float(grid(rng)), float(grid(rng)), float(grid(rng) % 2))
                            : glm::vec3(u11(rng), u11(rng), u11(rng));
            packets[t / kPacketLanes].set(t % kPacketLanes, uint32_t(t), v[t][0], v[t][1], v[t][2]);
        }
        for (int k = 0; k < 24; ++k) {
            Ray ray;
            if (on_grid) {
                const float x = 0.5f * float(k % 8) - 0.5f, y = 0.5f * float(k / 3) - 0.5f;
                ray.origin = k % 2 ? glm::vec3(x, y, 3.f) : glm::vec3(x, y, -3.f);
                ray.dir = {0.f, 0.f, k % 2 ? -1.f : 1.f};
            } else {
                ray.origin = 3.f * glm::vec3(u11(rng), u11(rng), u11(rng));
                ray.dir = glm::vec3(u11(rng), u11(rng), u11(rng)) - 0.3f * ray.origin;
            }
            const ShearedRay sr(ray);
            int expect = 0;
            for (int t = 0; t < 16; ++t) {
                const std::array<float, 3> e = edge_functions(sr, v[t][0], v[t][1], v[t][2]);
                expect |= int(!line_misses(e)) << t;
                (line_misses(e) ? dropped : kept) += 1;
                zero_mixed += zero_and_mixed(e);
            }
            wrong += kept_at_every_width<PacketFilter::line>(packets, sr) != expect;
            // Five lanes left: the packet is read twice, and only its lanes count.
            if (cpu_supports(SimdIsa::avx512))
                wrong += kept_avx512(packets, 0, 5, sr, 0x1f) != (expect & 0x1f);
        }
    }
    INFO(dropped << " lanes dropped, " << kept << " kept, " << zero_mixed << " zero and mixed");
    CHECK(wrong == 0);
    CHECK(dropped > 10000);
    CHECK(kept > 10000);
    CHECK(zero_mixed > 500);
}

// PacketFilter::line_and_behind also drops the lanes whose triangle the line crosses behind the
// origin, when the ray starts at tmin >= 0, and keeps every one it crosses ahead. A filter that
// never dropped those would still give every right answer (the scalar test rejects them), so only
// this test sees it. Each triangle is made around the point where the line crosses it, at a known
// distance along the ray, which is the oracle.
TEST_CASE("the packet filter drops the triangles behind the origin, and only those", "[traverse]") {
    std::mt19937 rng(29);
    std::uniform_real_distribution<float> u01(0.f, 1.f), u11(-1.f, 1.f);
    size_t wrong = 0, behind_dropped = 0, ahead_kept = 0, kept_for_negative_tmin = 0;
    for (int round = 0; round < 300; ++round) {
        Ray ray;
        ray.origin = 4.f * glm::vec3(u11(rng), u11(rng), u11(rng));
        ray.dir = glm::vec3(u11(rng), u11(rng), u11(rng)) + glm::vec3(0.f, 0.f, 0.05f);
        float crossing[16];
        TrianglePacket packets[2] = {};
        for (int t = 0; t < 16; ++t) {
            // Distances of 0.05 to 3 ray lengths, behind for even triangles, ahead for odd ones.
            crossing[t] = (t % 2 ? 1.f : -1.f) * (0.05f + 2.95f * u01(rng));
            const glm::vec3 c = ray.origin + crossing[t] * ray.dir;
            glm::vec3 q[3];
            for (glm::vec3& p : q) p = 1.5f * glm::vec3(u11(rng), u11(rng), u11(rng));
            // Shifted so that c is their mean, well inside the triangle.
            const glm::vec3 mean = (q[0] + q[1] + q[2]) / 3.f;
            for (glm::vec3& p : q) p += c - mean;
            packets[t / kPacketLanes].set(t % kPacketLanes, uint32_t(t), q[0], q[1], q[2]);
        }
        // Lanes the line misses by the edge functions (PacketFilter::line's own drop) aside.
        const int line = kept_at_every_width<PacketFilter::line>(packets, ShearedRay(ray));
        const int behind =
            kept_at_every_width<PacketFilter::line_and_behind>(packets, ShearedRay(ray));
        Ray earlier = ray;
        earlier.tmin = -4.f;  // tmin < 0: a triangle behind the origin may be hit
        const int negative =
            kept_at_every_width<PacketFilter::line_and_behind>(packets, ShearedRay(earlier));
        if (line < 0 || behind < 0 || negative < 0) {
            ++wrong;
            continue;
        }
        for (int t = 0; t < 16; ++t) {
            if (!(line >> t & 1)) continue;  // a thin sliver the line misses
            const bool kept = behind >> t & 1;
            if (crossing[t] < 0.f) {
                wrong += kept;
                behind_dropped += !kept;
            } else {
                wrong += !kept;
                ahead_kept += kept;
            }
            wrong += !(negative >> t & 1);
            kept_for_negative_tmin += negative >> t & 1;
        }
    }
    INFO(behind_dropped << " behind dropped, " << ahead_kept << " ahead kept, "
                        << kept_for_negative_tmin << " kept with tmin < 0");
    CHECK(wrong == 0);
    CHECK(behind_dropped > 1500);
    CHECK(ahead_kept > 1500);
    CHECK(kept_for_negative_tmin > 3000);
}
