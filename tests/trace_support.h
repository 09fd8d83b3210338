#pragma once
// What the traversal tests share: awkward rays, the meshes they walk, brute force's answers as the
// oracle, and the comparison of a tree's answers with them in every instruction set.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstring>
#include <sstream>

#include "test_support.h"
#include "trace/trace.h"

namespace tracetest {

using namespace dr;

inline std::string describe(const Ray& r) {
    std::ostringstream s;
    s.precision(9);
    s << "ray o=(" << r.origin.x << " " << r.origin.y << " " << r.origin.z << ") d=(" << r.dir.x
      << " " << r.dir.y << " " << r.dir.z << ") tmin=" << r.tmin << " tmax=" << r.tmax;
    return s.str();
}

inline std::string describe(const Hit& h) {
    std::ostringstream s;
    s.precision(9);
    if (h.found())
        s << "prim " << h.prim << " t " << h.t << " u " << h.u << " v " << h.v;
    else
        s << "miss (t " << h.t << ")";
    return s.str();
}

inline bool same_hit(const Hit& a, const Hit& b) {
    if (a.prim != b.prim) return false;
    if (!a.found()) return std::isinf(a.t) && std::isinf(b.t);
    // Exact: the same triangle test ran on the same triangle.
    return std::memcmp(&a.t, &b.t, sizeof(float)) == 0 && a.u == b.u && a.v == b.v;
}

// Randomly -0.0 or +0.0.
inline float signed_zero(std::mt19937& rng) {
    return (rng() & 1) ? -0.f : 0.f;
}

// Thousands of rays of every awkward kind aimed at (and around) `mesh`.
inline std::vector<Ray> awkward_rays(const TriangleMesh& mesh, uint32_t count, uint32_t seed) {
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

inline std::vector<Case> traverse_meshes() {
    std::vector<Case> out;
    out.push_back({"icosphere(3)", make_icosphere(3)});
    out.push_back({"torus 32x16", make_torus(1.f, 0.3f, 32, 16)});
    out.push_back({"box", make_box(2.f, 1.f, 0.5f)});
    out.push_back({"soup 1500", make_triangle_soup(1500, 0.08f, 3)});
    out.push_back({"flat grid 20x20", drtest::make_grid(20, [](float, float) { return 0.f; })});
    return out;
}

inline void sine_deform(TriangleMesh& m) {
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

inline size_t compare_with_brute_force(const Bvh& bvh, const TriangleMesh& mesh,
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
inline size_t compare_with_brute_force(const MeshTraceTree& tree, const std::vector<Ray>& rays,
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

// Shadow-like rays: a row-major grid of origins in the plane y = 0 of a triangle soup, all
// towards one sun, so that neighbouring rays tend to be blocked by the same leaf.
inline std::vector<Ray> sun_rays(const TriangleMesh& mesh, int side) {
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

}  // namespace tracetest
