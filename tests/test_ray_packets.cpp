// Packets of coherent rays get, ray by ray, what single rays and brute force get, and count each
// ray's own work.
#include <algorithm>
#include <array>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstring>
#include <numeric>

#include "trace_support.h"

using namespace dr;
using namespace tracetest;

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
                    TraceCounters work;
                    const int walked = trace_any_packet(tree, &rays[at], n, blocked, work,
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
