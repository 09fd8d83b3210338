// The tree over time (trace/motion_trace_tree.h) and its kernels: rays at a time against brute
// force over the triangles interpolated to that time by lerp_step, on every instruction set; refit
// against boxes recomputed from scratch per step; a mesh that does not move against the static
// tree.
#include <catch2/catch.hpp>
#include <cstring>
#include <random>

#include "bvh/mesh_bvh.h"
#include "bvh/metrics.h"
#include "geom/motion_time.h"
#include "test_support.h"
#include "trace/motion_trace_tree.h"
#include "trace/trace.h"
#include "trace_support.h"

namespace {

using namespace dr;
using tracetest::describe;
using tracetest::same_hit;

// `base` at S steps, each vertex displaced by a random vector of length up to `speed` per step.
MotionMesh moving(const TriangleMesh& base, int steps, float speed, uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(-1.f, 1.f);
    MotionMesh m;
    m.indices = base.indices;
    m.positions.assign(size_t(steps), base.current);
    for (size_t v = 0; v < base.current.size(); ++v) {
        const glm::vec3 velocity = glm::vec3(u(rng), u(rng), u(rng)) * speed;
        for (int s = 1; s < steps; ++s) {
            const glm::vec3 jitter = glm::vec3(u(rng), u(rng), u(rng)) * (0.3f * speed);
            m.positions[size_t(s)][v] = m.positions[size_t(s - 1)][v] + velocity + jitter;
        }
    }
    return m;
}

// The mesh at `time`: every vertex lerp_step'd between its segment's steps (the oracle's mesh).
TriangleMesh at_time(const MotionMesh& m, float time) {
    const StepTime st = step_time(time, m.steps());
    TriangleMesh out;
    out.indices = m.indices;
    const auto &a = m.positions[size_t(st.segment)], &b = m.positions[size_t(st.segment) + 1];
    out.current.resize(a.size());
    for (size_t v = 0; v < a.size(); ++v) out.current[v] = lerp_step(a[v], b[v], st.f);
    out.rest = out.current;
    return out;
}

// Times to test: the steps themselves (0, k / (S - 1), 1) and random ones.
std::vector<float> test_times(int steps, std::mt19937& rng, int random) {
    std::vector<float> t{0.f, 1.f};
    for (int k = 1; k < steps - 1; ++k) t.push_back(float(k) / float(steps - 1));
    std::uniform_real_distribution<float> u(0.f, 1.f);
    for (int i = 0; i < random; ++i) t.push_back(u(rng));
    return t;
}

struct Disagreements {
    size_t bad = 0, hits = 0, rays = 0;
};

// Every ray of `rays` at `time` in every instruction set, closest (one by one and in packets,
// with normals) and any hit, against brute force on the mesh at that time. All instruction sets
// must also do the same work.
void compare_at(const MotionTraceTree& tree, const MotionMesh& m, const std::vector<Ray>& rays,
                float time, Disagreements& d) {
    const TriangleMesh now = at_time(m, time);
    std::vector<Hit> expect(rays.size());
    std::vector<uint8_t> expect_any(rays.size());
    for (size_t i = 0; i < rays.size(); ++i) {
        expect[i] = drtest::brute_closest(now, rays[i]);
        expect_any[i] = drtest::brute_any(now, rays[i]);
        d.hits += expect[i].found();
    }
    d.rays += rays.size();
    const std::vector<float> times(rays.size(), time);
    const SimdIsa chosen = trace_isa();
    std::vector<TraceCounters> work;
    for (SimdIsa isa : kSimdIsas) {
        if (!cpu_supports(isa)) continue;
        set_trace_isa(isa);
        INFO("instruction set " << to_string(isa) << ", time " << time);
        TraceCounters c;
        std::vector<Hit> packed(rays.size());
        std::vector<glm::vec3> normals(rays.size());
        trace_closest_packet_at(tree, rays.data(), times.data(), int(rays.size()), packed.data(), c,
                                normals.data());
        for (size_t i = 0; i < rays.size(); ++i) {
            glm::vec3 n;
            const Hit h = trace_closest_at(tree, rays[i], time, c, &n);
            const bool any = trace_any_at(tree, rays[i], time, c);
            bool ok =
                same_hit(h, expect[i]) && same_hit(packed[i], h) && any == bool(expect_any[i]);
            if (ok && h.found()) {
                const glm::uvec3 t = now.indices[h.prim];
                const glm::vec3 p0 = now.current[t.x];
                const glm::vec3 want = glm::cross(now.current[t.y] - p0, now.current[t.z] - p0);
                ok = std::memcmp(&n, &want, sizeof n) == 0 &&
                     std::memcmp(&n, &normals[i], sizeof n) == 0;
            }
            if (!ok) {
                if (d.bad < 5)
                    FAIL_CHECK("ray " << i << ": " << describe(rays[i])
                                      << "\n  tree:  " << describe(h) << " any " << any
                                      << "\n  brute: " << describe(expect[i]) << " any "
                                      << int(expect_any[i]));
                ++d.bad;
            }
        }
        std::vector<uint8_t> blocked(rays.size());
        trace_any_packet_at(tree, rays.data(), times.data(), int(rays.size()),
                            reinterpret_cast<bool*>(blocked.data()), c);
        for (size_t i = 0; i < rays.size(); ++i)
            if (blocked[i] != expect_any[i]) ++d.bad;
        work.push_back(c);
    }
    set_trace_isa(chosen);
    for (const TraceCounters& w : work) {
        CHECK(w.box_tests == work[0].box_tests);
        CHECK(w.tri_tests == work[0].tri_tests);
    }
}

MotionTraceTree built(Bvh& bvh, const MotionMesh& m, int leaf_size = 16) {
    MotionTraceTree tree;
    BuildWorkspace ws;
    BuildOptions o;
    o.leaf_size = leaf_size;
    build_motion_tree(bvh, tree, m, o, ws);
    return tree;
}

TriangleMesh step_mesh(const MotionMesh& m, int step) {
    TriangleMesh out;
    out.indices = m.indices;
    out.current = m.positions[size_t(step)];
    out.rest = out.current;
    return out;
}

// Every binary node's box at every step, and its union box, against the union of its triangles'
// boxes recomputed from scratch, the wide slot of every node that has one likewise, and every
// leaf's packets against its triangles' vertices at each step; and the validator on the union
// tree.
void check_boxes(const Bvh& bvh, const MotionTraceTree& tree, const MotionMesh& m) {
    CHECK(validate(bvh, motion_triangle_boxes(m)).empty());
    size_t bad = 0;
    std::vector<TriangleMesh> steps;
    for (int s = 0; s < m.steps(); ++s) steps.push_back(step_mesh(m, s));
    for (uint32_t i = 0; i < bvh.nodes.size(); ++i) {
        Aabb all;
        for (int s = 0; s < m.steps(); ++s) {
            const Aabb want = drtest::subtree_box(bvh, steps[size_t(s)], i);
            all.grow(want);
            if (!drtest::same_bits(step_box_of_node(tree, bvh, i, s), want)) ++bad;
        }
        if (!drtest::same_bits(bvh.nodes[i].box(), all)) ++bad;
        const uint32_t slot = tree.wide.slot_of[i];
        if (slot == kNoSource) continue;
        const uint32_t node = slot / kWidth;
        const int k = int(slot % kWidth);
        for (int s = 0; s < m.steps(); ++s) {
            const StepSlots& row = *tree.slots_at(node, s);
            const Aabb want = drtest::subtree_box(bvh, steps[size_t(s)], i);
            const Aabb got{{row.lo[0][k], row.lo[1][k], row.lo[2][k]},
                           {row.hi[0][k], row.hi[1][k], row.hi[2][k]}};
            if (!drtest::same_bits(got, want)) ++bad;
        }
        const Node& n = bvh.nodes[i];
        if (n.count == 0) continue;
        const uint32_t first = tree.wide.nodes[node].first[k];
        for (uint32_t j = 0; j < n.count; ++j) {
            const uint32_t prim = bvh.prims[n.first + j];
            const glm::uvec3 t = m.indices[prim];
            for (int s = 0; s < m.steps(); ++s) {
                const TrianglePacket& p = *tree.packet_at(first + j / kPacketLanes, s);
                const int lane = int(j % kPacketLanes);
                const auto& pos = m.positions[size_t(s)];
                if (p.prim[lane] != prim || p.vertex(0, lane) != pos[t.x] ||
                    p.vertex(1, lane) != pos[t.y] || p.vertex(2, lane) != pos[t.z])
                    ++bad;
            }
        }
    }
    CHECK(bad == 0);
}

}  // namespace

TEST_CASE("step_time puts the steps where they belong", "[motion]") {
    for (int steps : {2, 3, 4, 7}) {
        for (int k = 0; k < steps; ++k) {
            const StepTime st = step_time(float(k) / float(steps - 1), steps);
            CHECK(st.segment >= 0);
            CHECK(st.segment <= steps - 2);
            CHECK(float(st.segment) + st.f == float(k));
        }
        CHECK(step_time(-1.f, steps).segment == 0);
        CHECK(step_time(-1.f, steps).f == 0.f);
        CHECK(step_time(2.f, steps).segment == steps - 2);
        CHECK(step_time(2.f, steps).f == 1.f);
        CHECK(step_time(std::nanf(""), steps).f == 0.f);
    }
}

TEST_CASE("Rays at a time agree with brute force on the mesh at that time", "[motion]") {
    std::mt19937 rng(31);
    for (int steps : {2, 3, 4}) {
        for (const auto& c : tracetest::traverse_meshes()) {
            INFO(c.name << ", " << steps << " steps");
            const MotionMesh m = moving(c.mesh, steps, 0.1f, 7 + uint32_t(steps));
            Bvh bvh;
            const MotionTraceTree tree = built(bvh, m);
            Disagreements d;
            for (float time : test_times(steps, rng, 3)) {
                const std::vector<Ray> rays =
                    tracetest::awkward_rays(at_time(m, time), 300, uint32_t(rng()));
                compare_at(tree, m, rays, time, d);
            }
            CHECK(d.bad == 0);
            CHECK(d.hits > d.rays / 10);
        }
    }
}

TEST_CASE("Rays at random times each agree with brute force", "[motion]") {
    const MotionMesh m = moving(make_icosphere(3), 3, 0.2f, 5);
    Bvh bvh;
    const MotionTraceTree tree = built(bvh, m, 4);
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> u(0.f, 1.f);
    const std::vector<Ray> rays = tracetest::awkward_rays(at_time(m, 0.5f), 400, 9);
    std::vector<float> times(rays.size());
    for (float& t : times) t = u(rng);
    const SimdIsa chosen = trace_isa();
    for (SimdIsa isa : kSimdIsas) {
        if (!cpu_supports(isa)) continue;
        set_trace_isa(isa);
        INFO("instruction set " << to_string(isa));
        TraceCounters c;
        std::vector<Hit> packed(rays.size());
        trace_closest_packet_at(tree, rays.data(), times.data(), int(rays.size()), packed.data(),
                                c);
        size_t bad = 0;
        for (size_t i = 0; i < rays.size(); ++i) {
            const TriangleMesh now = at_time(m, times[i]);
            const Hit want = drtest::brute_closest(now, rays[i]);
            if (!same_hit(packed[i], want) ||
                trace_any_at(tree, rays[i], times[i], c) != drtest::brute_any(now, rays[i]))
                ++bad;
        }
        CHECK(bad == 0);
    }
    set_trace_isa(chosen);
}

// Large coordinates, tiny triangles, leaves of one triangle each (so each box is tight around
// its triangle at both steps) and fast motion: interpolation rounds most here, and rays aimed at
// the interpolated vertices and edge midpoints find the triangle only if every box holds it.
TEST_CASE("Interpolated boxes hold the interpolated triangles for every rounding", "[motion]") {
    std::mt19937 rng(77);
    std::uniform_real_distribution<float> u(-1.f, 1.f);
    for (float scale : {1e-3f, 1.f, 3e5f, 1e7f}) {
        INFO("scale " << scale);
        MotionMesh m;
        m.positions.assign(2, {});
        for (uint32_t t = 0; t < 200; ++t) {
            const glm::vec3 c = glm::vec3(u(rng), u(rng), u(rng)) * scale;
            const glm::vec3 move = glm::vec3(u(rng), u(rng), u(rng)) * scale;
            for (int k = 0; k < 3; ++k) {
                const glm::vec3 e = glm::vec3(u(rng), u(rng), u(rng)) * (scale * 1e-4f);
                m.positions[0].push_back(c + e);
                m.positions[1].push_back(c + move + e * 1.7f);
            }
            m.indices.push_back({3 * t, 3 * t + 1, 3 * t + 2});
        }
        Bvh bvh;
        const MotionTraceTree tree = built(bvh, m, 1);
        Disagreements d;
        std::uniform_real_distribution<float> u01(0.f, 1.f);
        for (int k = 0; k < 12; ++k) {
            const float time = u01(rng);
            const TriangleMesh now = at_time(m, time);
            std::vector<Ray> rays;
            for (const glm::uvec3& t : now.indices)
                for (int v = 0; v < 3; ++v) {
                    const glm::vec3 p = now.current[t[v]];
                    const glm::vec3 q = 0.5f * (p + now.current[t[(v + 1) % 3]]);
                    for (const glm::vec3& target : {p, q}) {
                        Ray r;
                        r.dir = drtest::random_unit(rng);
                        r.origin = target - r.dir * (2.f * scale);
                        rays.push_back(r);
                    }
                }
            compare_at(tree, m, rays, time, d);
        }
        CHECK(d.bad == 0);
        CHECK(d.hits > d.rays / 4);
    }
}

TEST_CASE("A triangle moving fast across a box's edge is found at every time", "[motion]") {
    // A grid that stays, and one small triangle that sweeps across all of it in one shutter.
    TriangleMesh grid = drtest::make_grid(16, [](float, float) { return 0.f; });
    MotionMesh m;
    m.indices = grid.indices;
    m.positions.assign(2, grid.current);
    const uint32_t v0 = uint32_t(grid.current.size());
    for (const glm::vec3& p : {glm::vec3(-3, 0.5f, -0.01f), glm::vec3(-2.98f, 0.5f, -0.01f),
                               glm::vec3(-2.99f, 0.52f, -0.01f)}) {
        m.positions[0].push_back(p);
        m.positions[1].push_back(p + glm::vec3(6, 0, 0));
    }
    m.indices.push_back({v0, v0 + 1, v0 + 2});
    const uint32_t mover = uint32_t(m.indices.size() - 1);
    Bvh bvh;
    const MotionTraceTree tree = built(bvh, m, 2);
    const SimdIsa chosen = trace_isa();
    for (SimdIsa isa : kSimdIsas) {
        if (!cpu_supports(isa)) continue;
        set_trace_isa(isa);
        for (int k = 0; k <= 64; ++k) {
            const float time = float(k) / 64.f;
            const TriangleMesh now = at_time(m, time);
            const glm::uvec3 t = now.indices[mover];
            Ray r;
            r.origin = (now.current[t.x] + now.current[t.y] + now.current[t.z]) / 3.f;
            r.origin.z = -1.f;
            r.dir = {0, 0, 1};
            TraceCounters c;
            INFO(to_string(isa) << " time " << time);
            CHECK(trace_closest_at(tree, r, time, c).prim == mover);
            CHECK(trace_any_at(tree, r, time, c));
        }
    }
    set_trace_isa(chosen);
}

TEST_CASE("Refit gives every step's boxes exactly and allocates nothing", "[motion]") {
    for (int steps : {2, 3, 4}) {
        INFO(steps << " steps");
        MotionMesh m = moving(make_triangle_soup(40000, 0.02f, 4), steps, 0.05f, 11);
        Bvh bvh;
        MotionTraceTree tree = built(bvh, m);
        check_boxes(bvh, tree, m);
        const MotionMesh moved = moving(make_triangle_soup(40000, 0.02f, 4), steps, 0.2f, 12);
        m.positions = moved.positions;
        const auto* slots = tree.step_slots.data();
        const auto* packets = tree.packets.data();
        refit_motion_tree(bvh, tree, m);
        CHECK(tree.step_slots.data() == slots);
        CHECK(tree.packets.data() == packets);
        check_boxes(bvh, tree, m);
        std::mt19937 rng(5);
        Disagreements d;
        for (float time : test_times(steps, rng, 2))
            compare_at(tree, m, tracetest::awkward_rays(at_time(m, time), 150, uint32_t(rng())),
                       time, d);
        CHECK(d.bad == 0);
    }
}

TEST_CASE("A mesh that does not move traces as its static tree does", "[motion]") {
    for (const auto& c : tracetest::traverse_meshes()) {
        INFO(c.name);
        TriangleMesh mesh = c.mesh;
        tracetest::sine_deform(mesh);
        const Bvh sbvh = build_bvh(mesh);
        const MeshTraceTree still = make_trace_tree(sbvh, mesh);
        for (int steps : {2, 3}) {
            MotionMesh m;
            m.indices = mesh.indices;
            m.positions.assign(size_t(steps), mesh.current);
            Bvh bvh;
            const MotionTraceTree tree = built(bvh, m);
            const std::vector<Ray> rays = tracetest::awkward_rays(mesh, 500, 3);
            std::mt19937 rng(8);
            const SimdIsa chosen = trace_isa();
            for (SimdIsa isa : kSimdIsas) {
                if (!cpu_supports(isa)) continue;
                set_trace_isa(isa);
                size_t bad = 0;
                for (float time : test_times(steps, rng, 2))
                    for (const Ray& r : rays) {
                        TraceCounters a, b;
                        if (!same_hit(trace_closest_at(tree, r, time, a),
                                      trace_closest(still, r, b)) ||
                            trace_any_at(tree, r, time, a) != trace_any(still, r, b))
                            ++bad;
                    }
                CHECK(bad == 0);
            }
            set_trace_isa(chosen);
        }
    }
}

TEST_CASE("A motion mesh with a bad step is refused", "[motion]") {
    MotionMesh m;
    m.indices = {{0, 1, 2}};
    m.positions = {{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}};
    CHECK_THROWS_AS(check_motion_mesh(m), InputError);
    m.positions.push_back({{0, 0, 0}, {1, 0, 0}});
    CHECK_THROWS_AS(check_motion_mesh(m), InputError);
    m.positions[1].push_back({0, 1, 0});
    CHECK_NOTHROW(check_motion_mesh(m));
    m.indices.push_back({0, 1, 3});
    CHECK_THROWS_AS(check_motion_mesh(m), InputError);
}

// lerp_step is not monotone in its first operand: with Y = 2^30 + 256, Y - 64 rounds up (a tie,
// to even) and Y - (64 + 2^-17) down, so at f = 1/2 the vertex that starts at 64 + 2^-17 lands a
// unit (64) below the one that starts at 64, and the box interpolated from the bounds (64 at step
// 0, Y at step 1) lies wholly above that vertex: unwidened, the triangle's interpolated box is
// empty. Rays through the interpolated triangle find it only if the widening is sound.
TEST_CASE("A box whose interpolation rounds past its triangle is widened to hold it", "[motion]") {
    const float y = 0x1p30f + 256.f, lo = 64.f, up = 64.f + 0x1p-17f;
    MotionMesh m;
    m.positions.assign(2, {});
    for (int k = 0; k < 24; ++k) {
        const float z = 40.f * float(k);
        const glm::vec3 off(0, float(k % 3), z);
        const uint32_t v = uint32_t(m.positions[0].size());
        // a, b, d: a starts lowest in x, b and d one float above it; all end at Y.
        m.positions[0].insert(
            m.positions[0].end(),
            {glm::vec3(lo, 0, 5) + off, glm::vec3(up, 0, 0) + off, glm::vec3(up, 0, 10) + off});
        m.positions[1].insert(
            m.positions[1].end(),
            {glm::vec3(y, 0, 5) + off, glm::vec3(y, 0, 0) + off, glm::vec3(y, 0, 10) + off});
        m.indices.push_back({v, v + 1, v + 2});
    }
    const float time = 0.5f;
    const TriangleMesh now = at_time(m, time);
    REQUIRE(now.current[1].x < lerp_step(lo, y, 0.5f));  // the rounding this case is about
    Bvh bvh;
    const MotionTraceTree tree = built(bvh, m, 1);
    std::mt19937 rng(4);
    std::uniform_real_distribution<float> u01(0.f, 1.f);
    std::vector<Ray> rays;
    for (const glm::uvec3& t : now.indices)
        for (int i = 0; i < 40; ++i) {
            float a = u01(rng), b = u01(rng);
            if (a + b > 1.f) a = 1.f - a, b = 1.f - b;
            const glm::dvec3 p0 = now.current[t.x], p1 = now.current[t.y], p2 = now.current[t.z];
            const glm::vec3 target(p0 + double(a) * (p1 - p0) + double(b) * (p2 - p0));
            Ray r;
            r.dir = glm::normalize(glm::vec3(u01(rng) - 0.5f, 1.f, u01(rng) - 0.5f));
            r.origin = target - r.dir * 3.f;
            rays.push_back(r);
        }
    Disagreements d;
    compare_at(tree, m, rays, time, d);
    CHECK(d.bad == 0);
    CHECK(d.hits > d.rays / 4);
}

TEST_CASE("A motion mesh without triangles builds an empty tree that nothing hits", "[motion]") {
    MotionMesh m;
    m.positions.assign(3, {glm::vec3(0), glm::vec3(1, 0, 0)});
    Bvh bvh;
    MotionTraceTree tree = built(bvh, m);
    CHECK(tree.empty());
    refit_motion_tree(bvh, tree, m);
    TraceCounters c;
    Ray r;
    CHECK(!trace_closest_at(tree, r, 0.5f, c).found());
    CHECK(!trace_any_at(tree, r, 0.5f, c));
}
