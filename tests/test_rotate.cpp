// Tree rotations over refit trees: the contract is kept (layout, leaves, exact boxes), the SAH
// cost never rises, rays get brute force's answers in every instruction set, and the result does
// not depend on the run or the thread count.
#include "bvh/rotate.h"

#include <tbb/global_control.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <chrono>
#include <cstring>
#include <ctime>
#include <numeric>
#include <random>
#include <tuple>

#include "anim/procedural.h"
#include "bvh/refit.h"
#include "trace_support.h"

using namespace dr;
using drtest::same_bits;

namespace {

// Every triangle of `loose` (three vertices of its own each) moved by its own random offset of
// up to `spread`: the refit tree's leaves stretch over the whole cloud.
void scatter_triangles(TriangleMesh& loose, float spread, uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(-spread, spread);
    for (const glm::uvec3& t : loose.indices) {
        const glm::vec3 off(u(rng), u(rng), u(rng));
        for (uint32_t v : {t.x, t.y, t.z}) loose.current[v] = loose.rest[v] + off;
    }
}

// Every vertex moved by its own random offset: triangles of a welded mesh stretch.
void scatter_vertices(TriangleMesh& mesh, float spread, uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(-spread, spread);
    for (size_t i = 0; i < mesh.rest.size(); ++i)
        mesh.current[i] = mesh.rest[i] + glm::vec3(u(rng), u(rng), u(rng));
}

// Every node's box recomputed from scratch, bottom up from the triangles' boxes (recursion of
// its own: neither refit's sweep nor the validator).
Aabb recompute(const Bvh& bvh, const TriangleMesh& mesh, uint32_t i, std::vector<Aabb>& boxes) {
    const Node& n = bvh.nodes[i];
    Aabb box;
    if (n.count > 0) {
        for (uint32_t k = 0; k < n.count; ++k)
            box.grow(mesh.triangle_bounds(bvh.prims[n.first + k]));
    } else {
        box = recompute(bvh, mesh, n.first, boxes);
        box.grow(recompute(bvh, mesh, n.first + 1, boxes));
    }
    boxes[i] = box;
    return box;
}

// How many nodes' boxes differ in any bit from the recomputation.
size_t inexact_nodes(const Bvh& bvh, const TriangleMesh& mesh) {
    std::vector<Aabb> boxes(bvh.nodes.size());
    recompute(bvh, mesh, 0, boxes);
    size_t bad = 0;
    for (size_t i = 0; i < boxes.size(); ++i) {
        if (same_bits(bvh.nodes[i].box(), boxes[i])) continue;
        if (bad < 5)
            FAIL_CHECK("node " << i << ": " << drtest::describe(bvh.nodes[i].box())
                               << " but from scratch " << drtest::describe(boxes[i]));
        ++bad;
    }
    return bad;
}

// The nodes of the subtree at i: the lowest and highest index below it and how many there are.
struct Span {
    uint32_t lo = UINT32_MAX, hi = 0, count = 0;
};

// Counts the nodes whose descendants do not fill one range from their first child (or that are
// not after their parent), by a walk of its own.
Span check_ranges(const Bvh& bvh, uint32_t i, size_t& scattered) {
    const Node& n = bvh.nodes[i];
    Span below;
    if (n.count > 0) return below;
    for (uint32_t c : {n.first, n.first + 1}) {
        if (c <= i || c >= bvh.nodes.size()) {
            ++scattered;
            continue;
        }
        const Span s = check_ranges(bvh, c, scattered);
        below.lo = std::min({below.lo, c, s.lo});
        below.hi = std::max({below.hi, c, s.count ? s.hi : c});
        below.count += 1 + s.count;
    }
    scattered += below.lo != n.first || below.hi + 1 - below.lo != below.count;
    return below;
}

size_t scattered_nodes(const Bvh& bvh) {
    size_t scattered = 0;
    check_ranges(bvh, 0, scattered);
    return scattered;
}

// The leaves as (first, count, box bits), sorted: what a rotation must keep, whatever the order.
std::vector<std::tuple<uint32_t, uint32_t, std::string>> leaves_of(const Bvh& bvh) {
    std::vector<std::tuple<uint32_t, uint32_t, std::string>> out;
    for (const Node& n : bvh.nodes)
        if (n.is_leaf()) {
            const Aabb box = n.box();
            out.emplace_back(n.first, n.count,
                             std::string(reinterpret_cast<const char*>(&box), sizeof(box)));
        }
    std::sort(out.begin(), out.end());
    return out;
}

// The same tree laid out breadth-first: children after parents, but a subtree's nodes scattered.
Bvh breadth_first(const Bvh& tree) {
    Bvh out;
    out.prims = tree.prims;
    out.nodes.push_back(tree.nodes[0]);
    for (size_t k = 0; k < out.nodes.size(); ++k) {
        Node node = out.nodes[k];  // `first` still indexes `tree`
        if (node.is_leaf()) continue;
        out.nodes.push_back(tree.nodes[node.first]);
        out.nodes.push_back(tree.nodes[node.first + 1]);
        node.first = uint32_t(out.nodes.size() - 2);
        out.nodes[k] = node;
    }
    return out;
}

struct NamedMesh {
    std::string name;
    TriangleMesh mesh;
    bool loose;  // every triangle has vertices of its own
};

std::vector<NamedMesh> deforming_meshes() {
    std::vector<NamedMesh> out;
    out.push_back({"loose icosphere(4)", drtest::unweld(make_icosphere(4)), true});
    out.push_back({"icosphere(4)", make_icosphere(4), false});
    out.push_back({"torus 64x32", make_torus(1.f, 0.3f, 64, 32), false});
    // Past refit's parallel threshold with leaves of one: the parallel paths of both passes.
    out.push_back({"soup 40000", make_triangle_soup(40000, 0.02f, 9), true});
    return out;
}

void deform(NamedMesh& m, float spread, uint32_t seed) {
    if (m.loose)
        scatter_triangles(m.mesh, spread, seed);
    else
        scatter_vertices(m.mesh, spread, seed);
}

// Everything a rotated tree must satisfy against the refit tree it came from.
void check_rotated(const Bvh& refit_tree, const Bvh& rotated, const RotateStats& stats,
                   const TriangleMesh& mesh) {
    const std::vector<std::string> problems = validate(rotated, triangle_boxes(mesh));
    INFO((problems.empty() ? std::string() : problems.front()));
    CHECK(problems.empty());
    REQUIRE(rotated.nodes.size() == refit_tree.nodes.size());
    CHECK(rotated.prims == refit_tree.prims);
    CHECK(leaves_of(rotated) == leaves_of(refit_tree));
    CHECK(scattered_nodes(rotated) == 0);
    CHECK(inexact_nodes(rotated, mesh) == 0);
    const TreeMetrics before = compute_metrics(refit_tree), after = compute_metrics(rotated);
    // The same sums in another order.
    CHECK(stats.sah_before == Approx(before.sah_cost).epsilon(1e-9));
    CHECK(stats.sah_after == Approx(after.sah_cost).epsilon(1e-9));
    CHECK(after.sah_cost <= before.sah_cost);
    CHECK(after.depth <= std::max(before.depth, kRotateMaxLevels));
    if (stats.rotations == 0) CHECK(same_bits(rotated, refit_tree));
}

}  // namespace

TEST_CASE("rotate: refit trees of exploding meshes keep the contract and exact boxes, SAH drops",
          "[rotate]") {
    RotateWorkspace ws;  // reused across sizes: stale contents must never leak
    for (NamedMesh& nm : deforming_meshes()) {
        for (const BuildOptions& opt : drtest::option_sets({1, 4, 16})) {
            INFO(nm.name << ", " << drtest::name_of(opt));
            TriangleMesh& mesh = nm.mesh;
            mesh.current = mesh.rest;
            Bvh bvh = build_bvh(mesh, opt);
            // Three frames of a growing explosion, each refit and rotated, so later rotations
            // start from rotated trees.
            for (int frame = 1; frame <= 3; ++frame) {
                INFO("frame " << frame);
                deform(nm, 0.5f * float(frame), uint32_t(frame));
                refit(bvh, mesh);
                REQUIRE(inexact_nodes(bvh, mesh) == 0);
                const Bvh refit_tree = bvh;
                const RotateStats stats = rotate_tree(bvh, ws);
                check_rotated(refit_tree, bvh, stats, mesh);
                // A strongly deformed refit tree always has swaps that pay.
                CHECK(stats.rotations > 0);
                CHECK(stats.sah_after < stats.sah_before);
            }
            // Refit's parallel sweep takes the rotated layout where the tree is large enough.
            if (bvh.nodes.size() >= refit_detail::kParallelNodes) CHECK(refit_detail::Plan(bvh).ok);
            // The rotated tree refits exactly after another deformation, serial or parallel.
            deform(nm, 2.f, 99);
            Bvh serial = bvh;
            refit(bvh, mesh);
            {
                tbb::global_control one(tbb::global_control::max_allowed_parallelism, 1);
                refit(serial, mesh);
            }
            CHECK(inexact_nodes(bvh, mesh) == 0);
            CHECK(same_bits(bvh, serial));
            CHECK(validate(bvh, triangle_boxes(mesh)).empty());
        }
    }
}

TEST_CASE(
    "rotate: the rotated tree and its trace tree give brute force's hits in every "
    "instruction set",
    "[rotate]") {
    using namespace tracetest;
    uint32_t seed = 700;
    for (Case& cs : traverse_meshes()) {
        for (const BuildOptions& opt : drtest::option_sets({1, 4, 16})) {
            INFO(cs.name << ", " << drtest::name_of(opt));
            TriangleMesh& mesh = cs.mesh;
            mesh.current = mesh.rest;
            Bvh bvh = build_bvh(mesh, opt);
            scatter_vertices(mesh, 0.3f, seed);
            refit(bvh, mesh);
            RotateWorkspace ws;
            const RotateStats stats = rotate_tree(bvh, ws);
            CHECK(stats.sah_after <= stats.sah_before);
            REQUIRE(validate(bvh, triangle_boxes(mesh)).empty());
            const std::vector<Ray> rays = awkward_rays(mesh, 2000, seed++);
            const BruteForce brute(mesh, rays);
            CHECK(brute.hits > rays.size() / 10);
            CHECK(compare_with_brute_force(bvh, mesh, rays, brute.closest, brute.any) == 0);
            CHECK(compare_with_brute_force(make_trace_tree(bvh, mesh), rays, brute.closest,
                                           brute.any) == 0);
        }
    }
}

TEST_CASE("rotate: the same tree gives the same output, run after run and on 1 or 2 threads",
          "[rotate]") {
    NamedMesh nm{"soup 60000", make_triangle_soup(60000, 0.02f, 21), true};
    for (const BuildOptions& opt : drtest::option_sets({1, 4})) {
        INFO(drtest::name_of(opt));
        nm.mesh.current = nm.mesh.rest;
        Bvh input = build_bvh(nm.mesh, opt);
        deform(nm, 1.f, 5);
        refit(input, nm.mesh);
        RotateWorkspace ws;
        Bvh a = input, b = input, one = input, two = input;
        const RotateStats sa = rotate_tree(a, ws);
        CHECK(sa.rotations > 0);
        rotate_tree(b, ws);  // the workspace now holds the first call's buffers
        {
            tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 1);
            RotateWorkspace fresh;
            rotate_tree(one, fresh);
        }
        {
            tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 2);
            RotateWorkspace fresh;
            rotate_tree(two, fresh);
        }
        CHECK(same_bits(a, b));
        CHECK(same_bits(a, one));
        CHECK(same_bits(a, two));
        // The swaps depend on the tree, not its layout: a breadth-first copy (which takes the
        // serial path) comes out laid out and swapped alike.
        Bvh scattered = breadth_first(input);
        REQUIRE(scattered_nodes(scattered) > 0);
        rotate_tree(scattered, ws);
        CHECK(same_bits(a, scattered));
    }
}

TEST_CASE("rotate: a fresh SAH build changes little; trees of 0, 1 and 3 nodes are untouched",
          "[rotate]") {
    for (NamedMesh& nm : deforming_meshes()) {
        INFO(nm.name);
        nm.mesh.current = nm.mesh.rest;
        deform(nm, 0.5f, 3);
        const Bvh built = build_bvh(nm.mesh);
        Bvh bvh = built;
        RotateWorkspace ws;
        const RotateStats stats = rotate_tree(bvh, ws);
        check_rotated(built, bvh, stats, nm.mesh);
        INFO("SAH " << stats.sah_before << " -> " << stats.sah_after << " in " << stats.rotations
                    << " rotations of " << bvh.nodes.size() / 2 << " interior nodes");
        CHECK(stats.sah_after >= 0.97 * stats.sah_before);
    }
    const TriangleMesh two =
        drtest::from_arrays({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {5, 5, 5}}, {{0, 1, 2}, {1, 2, 3}});
    BuildOptions leaf_one;
    leaf_one.leaf_size = 1;
    for (const Bvh& tree : {Bvh{}, build_bvh(two), build_bvh(two, leaf_one)}) {
        INFO(tree.nodes.size() << " nodes");
        Bvh bvh = tree;
        RotateWorkspace ws;
        const RotateStats stats = rotate_tree(bvh, ws);
        CHECK(stats.rotations == 0);
        CHECK(same_bits(bvh, tree));
        CHECK(stats.sah_before == stats.sah_after);
        if (!tree.empty()) CHECK(stats.sah_before == Approx(compute_metrics(tree).sah_cost));
    }
}

TEST_CASE("rotate: a badly paired tree is repaired by the swap that pairs neighbours", "[rotate]") {
    // Four unit triangles at x = 0, 1, 10, 11, built paired as neighbours, then moved so that
    // each pair holds one near and one far triangle: swapping grandchildren across pairs
    // restores neighbour pairs, and the root's children then hold {0, 1} and {10, 11}.
    auto tri = [](float x) {
        return std::array<glm::vec3, 3>{glm::vec3(x, 0, 0), glm::vec3(x + 0.5f, 0, 0),
                                        glm::vec3(x, 0.5f, 0)};
    };
    std::vector<glm::vec3> v;
    std::vector<glm::uvec3> f;
    for (float x : {0.f, 1.f, 10.f, 11.f}) {
        const uint32_t b = uint32_t(v.size());
        for (const glm::vec3& p : tri(x)) v.push_back(p);
        f.push_back({b, b + 1, b + 2});
    }
    TriangleMesh mesh = drtest::from_arrays(v, f);
    BuildOptions leaf_one;
    leaf_one.leaf_size = 1;
    Bvh bvh = build_bvh(mesh, leaf_one);
    REQUIRE(bvh.nodes.size() == 7);
    // Triangles 1 and 2 trade places: the pairs become {0, 10} and {1, 11} in space.
    const std::array<float, 4> moved{0.f, 10.f, 1.f, 11.f};
    for (uint32_t t = 0; t < 4; ++t)
        for (int k = 0; k < 3; ++k) mesh.current[3 * t + uint32_t(k)] = tri(moved[t])[k];
    refit(bvh, mesh);
    const Bvh refit_tree = bvh;
    RotateWorkspace ws;
    const RotateStats stats = rotate_tree(bvh, ws);
    check_rotated(refit_tree, bvh, stats, mesh);
    CHECK(stats.rotations == 1);
    auto pair_spread = [&](uint32_t node) { return bvh.nodes[node].box().extent().x; };
    const uint32_t c = bvh.nodes[0].first;
    CHECK(pair_spread(c) == 1.5f);
    CHECK(pair_spread(c + 1) == 1.5f);
}

TEST_CASE("rotate: deep trees grow no deeper than the level limit", "[rotate]") {
    // Triangles at x = 2^(i/4): the builders give trees near the depth cap. Shuffled positions
    // make many swaps pay, some of which would deepen the tree.
    std::vector<glm::vec3> v;
    std::vector<glm::uvec3> f;
    for (int i = -240; i <= 240; ++i) {
        const float x = std::exp2(float(i) / 4.f), s = 0.1f * x;
        const uint32_t b = uint32_t(v.size());
        v.push_back({x, 0, 0});
        v.push_back({x + s, 0, 0});
        v.push_back({x, s, s});
        f.push_back({b, b + 1, b + 2});
    }
    TriangleMesh mesh = drtest::from_arrays(v, f);
    for (const BuildOptions& opt : drtest::option_sets({1, 2})) {
        INFO(drtest::name_of(opt));
        mesh.current = mesh.rest;
        Bvh bvh = build_bvh(mesh, opt);
        std::mt19937 rng(4);
        std::vector<uint32_t> perm(mesh.triangle_count());
        std::iota(perm.begin(), perm.end(), 0u);
        std::shuffle(perm.begin(), perm.end(), rng);
        for (uint32_t t = 0; t < perm.size(); ++t)
            for (int k = 0; k < 3; ++k)
                mesh.current[3 * t + uint32_t(k)] = mesh.rest[3 * perm[t] + uint32_t(k)];
        RotateWorkspace ws;
        for (int pass = 0; pass < 4; ++pass) {
            refit(bvh, mesh);
            const Bvh refit_tree = bvh;
            const RotateStats stats = rotate_tree(bvh, ws);
            INFO("pass " << pass << ": depth " << compute_metrics(refit_tree).depth << " -> "
                         << compute_metrics(bvh).depth);
            check_rotated(refit_tree, bvh, stats, mesh);
        }
    }
}

// The SAH cost's interior part: what rotations can change (leaves keep their boxes).
double interior_sah(const Bvh& bvh) {
    const double root = bvh.nodes[0].box().area();
    double cost = 0;
    for (const Node& n : bvh.nodes)
        if (!n.is_leaf()) cost += n.box().area() / root;
    return cost;
}

double thread_cpu_ms() {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return 1e3 * double(ts.tv_sec) + 1e-6 * double(ts.tv_nsec);
}

// The least of `runs` timings of f(copy) on a fresh copy of `tree` each time, in ms, on at most
// `threads` threads: the least is what a loaded machine disturbs least. Also the calling thread's
// CPU time, all of the work on one thread, which waiting for a core does not count.
struct Timing {
    double wall = 1e300, cpu = 1e300;
};
template <class F>
Timing least_ms(const Bvh& tree, int threads, int runs, F&& f) {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, size_t(threads));
    Timing best;
    for (int r = 0; r < runs; ++r) {
        Bvh copy = tree;
        const auto t0 = std::chrono::steady_clock::now();
        const double c0 = thread_cpu_ms();
        f(copy);
        best.cpu = std::min(best.cpu, thread_cpu_ms() - c0);
        best.wall = std::min(best.wall, std::chrono::duration<double, std::milli>(
                                            std::chrono::steady_clock::now() - t0)
                                            .count());
    }
    return best;
}

// Rigid chunks: every triangle of `loose` moves with the cell of a coarse grid its centroid lies
// in, each cell by its own random offset (a fracture whose pieces hold many leaves).
void fracture(TriangleMesh& loose, float spread, float cell) {
    for (const glm::uvec3& t : loose.indices) {
        const glm::vec3 c = (loose.rest[t.x] + loose.rest[t.y] + loose.rest[t.z]) / 3.f;
        const glm::ivec3 q = glm::ivec3(glm::floor(c / cell));
        std::mt19937 rng(uint32_t(q.x * 73856093) ^ uint32_t(q.y * 19349663) ^
                         uint32_t(q.z * 83492791));
        std::uniform_real_distribution<float> u(-spread, spread);
        const glm::vec3 off(u(rng), u(rng), u(rng));
        for (uint32_t v : {t.x, t.y, t.z}) loose.current[v] = loose.rest[v] + off;
    }
}

// Not a test: figures for docs/performance.md, run by name.
TEST_CASE("rotate: SAH cost and time of refit, refit + rotate and rebuild on an exploding mesh",
          "[.rotate-benchmark]") {
    const TriangleMesh loose = anim::unweld(make_icosphere(8));
    const auto explode = anim::make_explode(anim::ExplodeParams{}, loose);
    const anim::RestInfo info = anim::measure_rest(loose.rest);
    for (const char* motion : {"explode", "fracture"})
        for (int leaf : {16, 4}) {
            BuildOptions opt;
            opt.leaf_size = leaf;
            TriangleMesh mesh = loose;
            const Bvh built = build_bvh(mesh, opt);
            Bvh refit_only = built, rotated = built, twice = built;
            RotateWorkspace ws;
            WARN(motion << ": " << mesh.triangle_count() << " triangles, leaf size " << leaf << ", "
                        << built.nodes.size() << " nodes");
            for (int frame = 1; frame <= 5; ++frame) {
                const float t = 0.2f * float(frame);
                mesh.current = loose.rest;
                if (motion[0] == 'e')
                    explode->apply(mesh.current, info, t);
                else
                    fracture(mesh, t, 0.25f);
                refit(refit_only, mesh);
                refit(rotated, mesh);
                const RotateStats s = rotate_tree(rotated, ws);
                refit(twice, mesh);
                rotate_tree(twice, ws);
                const RotateStats s2 = rotate_tree(twice, ws);
                const Bvh rebuilt = build_bvh(mesh, opt);
                WARN("t " << t << ": SAH (interior part) refit "
                          << compute_metrics(refit_only).sah_cost << " ("
                          << interior_sah(refit_only) << "), refit + rotate " << s.sah_after << " ("
                          << interior_sah(rotated) << "), rebuild "
                          << compute_metrics(rebuilt).sah_cost << " (" << interior_sah(rebuilt)
                          << "); " << s.rotations << " rotations; two passes a frame "
                          << s2.sah_after);
            }
            // Timings of the last frame's refit tree: refit, and rotate (whose workspace is
            // warm, as it is frame after frame).
            for (int threads : {1, 2}) {
                const Timing refit_ms =
                    least_ms(refit_only, threads, 5, [&](Bvh& b) { refit(b, mesh); });
                const Timing rotate_ms =
                    least_ms(refit_only, threads, 5, [&](Bvh& b) { rotate_tree(b, ws); });
                WARN(threads << " thread(s), least of 5: refit " << refit_ms.wall << " ms, rotate "
                             << rotate_ms.wall << " ms");
                if (threads == 1)
                    WARN("  CPU time on one thread: refit " << refit_ms.cpu << " ms, rotate "
                                                            << rotate_ms.cpu << " ms");
            }
            // The renderer's refit (with the trace tree) of the refit and the rotated tree: a
            // rotated tree's leaves no longer meet their triangles in increasing order.
            for (Bvh* tree : {&refit_only, &rotated}) {
                MeshTraceTree trace = make_trace_tree(*tree, mesh);
                tbb::global_control one(tbb::global_control::max_allowed_parallelism, 1);
                double best = 1e300;
                for (int r = 0; r < 5; ++r) {
                    const double c0 = thread_cpu_ms();
                    refit_mesh_tree(*tree, trace, mesh);
                    best = std::min(best, thread_cpu_ms() - c0);
                }
                WARN("  refit_mesh_tree CPU time, " << (tree == &rotated ? "rotated" : "refit")
                                                    << " tree: " << best << " ms");
            }
        }
}
