// Selective restructuring: every subtree rebuild stays inside its own node range and prim slots,
// leaves a valid tree with exact boxes, keeps every primitive, and traces as brute force does in
// every instruction set; the partial rebuild beats refit alone on SAH cost and does not depend on
// the thread count.
#include <tbb/global_control.h>

#include <array>
#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <set>

#include "anim/procedural.h"
#include "bvh/subtree_rebuild.h"
#include "io/mesh_io.h"
#include "test_support.h"
#include "trace_support.h"

using namespace dr;
using drtest::same_bits;

namespace {

// Rest positions moved by a twist about y, scaled by `amount`, and a per-vertex flight, scaled by
// `amount * fly`. On an unwelded mesh the triangles fly apart; on a welded one every vertex flies
// its own way.
void deform(TriangleMesh& m, float amount, uint32_t seed, float fly = 1.f) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(-1.f, 1.f);
    std::vector<glm::vec3> offset(m.rest.size());
    for (glm::vec3& o : offset) o = glm::vec3(u(rng), u(rng), u(rng));
    for (size_t i = 0; i < m.rest.size(); ++i) {
        const glm::vec3 p = m.rest[i];
        const float a = amount * 2.f * p.y, c = std::cos(a), s = std::sin(a);
        m.current[i] =
            glm::vec3{c * p.x - s * p.z, p.y, s * p.x + c * p.z} + amount * fly * offset[i];
    }
}

struct Subtree {
    uint32_t root = 0, lo = 0, hi = 0;  // the root and its descendants' range [lo, hi)
    std::vector<uint32_t> slots;        // prim slots of its leaves, ascending
    std::vector<uint32_t> prims;        // its primitive ids, ascending
};

// Walked here from the tree alone, independently of the code under test.
Subtree subtree_of(const Bvh& bvh, uint32_t root) {
    Subtree s;
    s.root = root;
    uint32_t leaves = 0;
    std::vector<uint32_t> stack{root};
    while (!stack.empty()) {
        const Node& n = bvh.nodes[stack.back()];
        stack.pop_back();
        if (n.is_leaf()) {
            ++leaves;
            for (uint32_t k = 0; k < n.count; ++k) {
                s.slots.push_back(n.first + k);
                s.prims.push_back(bvh.prims[n.first + k]);
            }
        } else {
            stack.push_back(n.first);
            stack.push_back(n.first + 1);
        }
    }
    if (!bvh.nodes[root].is_leaf()) {
        s.lo = bvh.nodes[root].first;
        s.hi = s.lo + 2 * leaves - 2;
    }
    std::sort(s.slots.begin(), s.slots.end());
    std::sort(s.prims.begin(), s.prims.end());
    return s;
}

bool inside(const Subtree& s, uint32_t node) {
    return node == s.root || (node >= s.lo && node < s.hi);
}

// Nodes and prim slots outside every given subtree, byte for byte; returns the number that
// differ.
size_t changes_outside(const Bvh& before, const Bvh& after, const std::vector<Subtree>& subs) {
    size_t changed = 0;
    for (uint32_t i = 0; i < before.nodes.size(); ++i) {
        if (std::any_of(subs.begin(), subs.end(), [&](const Subtree& s) { return inside(s, i); }))
            continue;
        changed += std::memcmp(&before.nodes[i], &after.nodes[i], sizeof(Node)) != 0;
    }
    std::vector<uint8_t> owned(before.prims.size(), 0);
    for (const Subtree& s : subs)
        for (uint32_t slot : s.slots) owned[slot] = 1;
    for (size_t k = 0; k < before.prims.size(); ++k)
        changed += !owned[k] && before.prims[k] != after.prims[k];
    return changed;
}

// Every node's box against the union of its subtree's triangle boxes, recomputed from scratch.
size_t inexact_boxes(const Bvh& bvh, const TriangleMesh& mesh) {
    size_t bad = 0;
    for (uint32_t i = 0; i < bvh.nodes.size(); ++i)
        bad += !same_bits(bvh.nodes[i].box(), drtest::subtree_box(bvh, mesh, i));
    return bad;
}

// Nodes whose subtree is not exactly the node and the range of 2L - 2 after its first child.
size_t scattered_subtrees(const Bvh& bvh) {
    size_t bad = 0;
    for (uint32_t i = 0; i < bvh.nodes.size(); ++i) {
        const Subtree s = subtree_of(bvh, i);
        std::vector<uint32_t> seen;
        std::vector<uint32_t> stack{i};
        while (!stack.empty()) {
            const uint32_t k = stack.back();
            stack.pop_back();
            if (k != i) seen.push_back(k);
            if (!bvh.nodes[k].is_leaf())
                stack.insert(stack.end(), {bvh.nodes[k].first, bvh.nodes[k].first + 1});
        }
        std::sort(seen.begin(), seen.end());
        bool ok = seen.size() == s.hi - s.lo;
        for (size_t k = 0; ok && k < seen.size(); ++k) ok = seen[k] == s.lo + k;
        bad += !ok;
    }
    return bad;
}

std::vector<uint32_t> sorted(std::vector<uint32_t> v) {
    std::sort(v.begin(), v.end());
    return v;
}

// One subtree rebuilt through the per-subtree entry point, and every property checked.
bool check_rebuild(Bvh& bvh, uint32_t root, const TriangleMesh& mesh, const BuildOptions& options,
                   BuildWorkspace& ws, SubtreeScratch& scratch) {
    const Bvh before = bvh;
    const Subtree sub = subtree_of(bvh, root);
    const std::vector<Aabb> boxes = triangle_boxes(mesh);
    const bool rebuilt = rebuild_subtree(bvh, root, boxes, options, ws, scratch);
    INFO("root " << root << " range " << sub.lo << ".." << sub.hi << " rebuilt " << rebuilt);
    if (!rebuilt) {
        CHECK(same_bits(before, bvh));
        return false;
    }
    const std::vector<std::string> problems = validate(bvh, boxes);
    INFO((problems.empty() ? std::string() : problems[0]));
    CHECK(problems.empty());
    CHECK(changes_outside(before, bvh, {sub}) == 0);
    const Subtree now = subtree_of(bvh, root);
    CHECK(now.lo == sub.lo);
    CHECK(now.hi == sub.hi);  // exactly as many leaves as before
    CHECK(now.slots == sub.slots);
    CHECK(now.prims == sub.prims);
    CHECK(sorted(bvh.prims) == sorted(before.prims));
    CHECK(inexact_boxes(bvh, mesh) == 0);
    CHECK(scattered_subtrees(bvh) == 0);
    return true;
}

struct TestMesh {
    std::string name;
    TriangleMesh mesh;
};

std::vector<TestMesh> deforming_meshes() {
    std::vector<TestMesh> out;
    out.push_back({"soup 3000", make_triangle_soup(3000, 0.05f, 7)});
    out.push_back({"torus 60x30", make_torus(1.f, 0.35f, 60, 30)});
    out.push_back({"icosphere(4)", make_icosphere(4)});
    return out;
}

// The tree built at rest, then refit to a strong deformation.
Bvh refit_tree(TriangleMesh& mesh, const BuildOptions& options, float amount, uint32_t seed) {
    mesh.current = mesh.rest;
    Bvh bvh = build_bvh(mesh, options);
    deform(mesh, amount, seed);
    refit(bvh, mesh);
    return bvh;
}

// Moves the primitives of node g's right child between those of its left child's two children:
// a valid tree whose left child's prim slots are no longer one run.
bool scatter_slots(Bvh& bvh, uint32_t g) {
    const Node& gn = bvh.nodes[g];
    if (gn.is_leaf() || bvh.nodes[gn.first].is_leaf()) return false;
    const uint32_t a = bvh.nodes[gn.first].first, b = a + 1, m = gn.first + 1;
    const Subtree sa = subtree_of(bvh, a), sb = subtree_of(bvh, b), sm = subtree_of(bvh, m);
    auto run = [](const Subtree& s) { return s.slots.back() + 1 - s.slots.front(); };
    if (run(sa) != sa.slots.size() || run(sb) != sb.slots.size() || run(sm) != sm.slots.size() ||
        sa.slots.back() + 1 != sb.slots.front() || sb.slots.back() + 1 != sm.slots.front())
        return false;
    const uint32_t nb = uint32_t(sb.slots.size()), nm = uint32_t(sm.slots.size());
    auto shift = [&](uint32_t root, int64_t by) {
        std::vector<uint32_t> stack{root};
        while (!stack.empty()) {
            Node& n = bvh.nodes[stack.back()];
            stack.pop_back();
            if (n.is_leaf())
                n.first = uint32_t(int64_t(n.first) + by);
            else
                stack.insert(stack.end(), {n.first, n.first + 1});
        }
    };
    const std::vector<uint32_t> old = bvh.prims;
    const uint32_t b0 = sb.slots.front();
    std::copy(old.begin() + b0 + nb, old.begin() + b0 + nb + nm, bvh.prims.begin() + b0);
    std::copy(old.begin() + b0, old.begin() + b0 + nb, bvh.prims.begin() + b0 + nm);
    shift(b, nm);
    shift(m, -int64_t(nb));
    return true;
}

}  // namespace

TEST_CASE("a subtree rebuild stays in its range, keeps its prims and leaves exact boxes",
          "[partial]") {
    for (const BuildOptions& options : drtest::option_sets({4, 16})) {
        for (TestMesh& tm : deforming_meshes()) {
            INFO(tm.name << ", " << drtest::name_of(options));
            Bvh bvh = refit_tree(tm.mesh, options, 0.8f, 3);
            BuildWorkspace ws;
            SubtreeScratch scratch;
            const uint32_t n = uint32_t(bvh.nodes.size());
            size_t rebuilt = 0, tried = 0, reshaped = 0;
            // Roots at every depth, rebuilt in turn on one tree from the deepest indices up, the
            // root itself last (rebuilding a fresh subtree again gives it back unchanged).
            for (uint32_t k = n / (1 + n / 97) + 1; k-- > 0;) {
                const uint32_t root = k * (1 + n / 97);
                if (root >= n) continue;
                if (bvh.nodes[root].is_leaf()) continue;
                ++tried;
                const Bvh before = bvh;
                rebuilt += check_rebuild(bvh, root, tm.mesh, options, ws, scratch);
                reshaped += !same_bits(before, bvh);
            }
            CHECK(rebuilt == tried);
            CHECK(tried > 30);
            CHECK(reshaped > tried / 4);  // the deformation left many subtrees worth rebuilding
            // A later deformation refits to exact boxes.
            deform(tm.mesh, 1.3f, 9);
            refit(bvh, tm.mesh);
            CHECK(validate(bvh, triangle_boxes(tm.mesh)).empty());
            CHECK(inexact_boxes(bvh, tm.mesh) == 0);
        }
    }
}

TEST_CASE("a subtree whose prim slots are not one run rebuilds into those slots", "[partial]") {
    for (const BuildOptions& options : drtest::option_sets({4, 16})) {
        TriangleMesh mesh = make_triangle_soup(4000, 0.05f, 11);
        INFO(drtest::name_of(options));
        Bvh bvh = refit_tree(mesh, options, 0.9f, 5);
        BuildWorkspace ws;
        SubtreeScratch scratch;
        size_t scattered = 0, rebuilt = 0;
        for (uint32_t g = 0; g < bvh.nodes.size(); g += 7) {
            if (!scatter_slots(bvh, g)) continue;
            ++scattered;
            REQUIRE(validate(bvh, triangle_boxes(mesh)).empty());
            rebuilt += check_rebuild(bvh, bvh.nodes[g].first, mesh, options, ws, scratch);
            rebuilt += check_rebuild(bvh, g, mesh, options, ws, scratch);
        }
        CHECK(scattered > 10);
        // A run boundary can leave no tree of the old leaf count; most subtrees still fit.
        CHECK(rebuilt > scattered);
    }
}

namespace {

// A subtree's SAH cost relative to its own area, recomputed by recursion.
double oracle_cost(const Bvh& bvh, uint32_t i) {
    const Node& n = bvh.nodes[i];
    const double a = n.box().area();
    if (n.is_leaf()) return a * n.count;
    return a + oracle_cost(bvh, n.first) + oracle_cost(bvh, n.first + 1);
}

double oracle_ratio(const Bvh& bvh, uint32_t i) {
    const double a = bvh.nodes[i].box().area();
    return a > 0 ? oracle_cost(bvh, i) / a : 0;
}

}  // namespace

TEST_CASE("rebuild_degraded_subtrees rebuilds degraded subtrees within budget and counts them",
          "[partial]") {
    const double growth = 1.5;
    for (const BuildOptions& options : drtest::option_sets({16})) {
        for (TestMesh& tm : deforming_meshes()) {
            INFO(tm.name << ", " << drtest::name_of(options));
            tm.mesh.current = tm.mesh.rest;
            Bvh bvh = build_bvh(tm.mesh, options);
            const Bvh at_rest = bvh;
            SubtreeQuality q;
            q.min_prims = 32;
            q.top_units = 0;  // no top treelet, which would move the roots checked here
            record_subtree_quality(bvh, q);
            BuildWorkspace ws;
            uint32_t total = 0;
            for (int frame = 1; frame <= 4; ++frame) {
                INFO("frame " << frame);
                deform(tm.mesh, 0.3f * float(frame), 3);
                refit(bvh, tm.mesh);
                const Bvh before = bvh;
                const std::vector<Aabb> boxes = triangle_boxes(tm.mesh);
                const SubtreeRebuildStats stats =
                    rebuild_degraded_subtrees(bvh, boxes, growth, options, ws, q);
                REQUIRE(stats.subtrees == q.rebuilt.size());
                CHECK(stats.top_units == 0);
                // The tree's whole cost before and after, as a sweep from scratch finds it.
                auto whole_cost = [](const Bvh& t) {
                    return oracle_ratio(t, 0) * double(t.nodes[0].box().area());
                };
                CHECK(stats.cost_before == Approx(whole_cost(before)).epsilon(1e-5));
                CHECK(stats.cost_after == Approx(whole_cost(bvh)).epsilon(1e-5));
                CHECK(stats.cost_after <= stats.cost_before);
                if (stats.subtrees > 0) CHECK(stats.cost_after < stats.cost_before);
                std::vector<Subtree> subs;
                uint32_t prims = 0;
                for (uint32_t root : q.rebuilt) {
                    CHECK(root != 0);
                    subs.push_back(subtree_of(before, root));
                    prims += uint32_t(subs.back().prims.size());
                    CHECK(subs.back().prims.size() >= q.min_prims);
                    CHECK(subs.back().prims == subtree_of(bvh, root).prims);
                    if (frame == 1)  // never rebuilt since the full build
                        CHECK(oracle_ratio(before, root) > growth * oracle_ratio(at_rest, root));
                    CHECK(q.at_build[root] ==
                          Approx(oracle_ratio(bvh, root)).epsilon(1e-5).margin(1e-6));
                }
                for (size_t a = 0; a < subs.size(); ++a)
                    for (size_t b = 0; b < subs.size(); ++b)
                        if (a != b) CHECK(!inside(subs[a], subs[b].root));
                CHECK(stats.prims == prims);
                CHECK(stats.prims <= q.max_share * double(bvh.prims.size()));
                CHECK(changes_outside(before, bvh, subs) == 0);
                CHECK(validate(bvh, boxes).empty());
                CHECK(inexact_boxes(bvh, tm.mesh) == 0);
                CHECK(sorted(bvh.prims) == sorted(before.prims));
                total += stats.subtrees;
            }
            CHECK(total > 0);
        }
    }
}

namespace {

// The leaves, which a top treelet rebuild moves but never changes, by their first prim slot.
std::vector<std::pair<uint32_t, float>> leaves_with_quality(const Bvh& bvh,
                                                            const SubtreeQuality& q) {
    std::vector<std::pair<uint32_t, float>> out;
    for (uint32_t i = 0; i < bvh.nodes.size(); ++i)
        if (bvh.nodes[i].is_leaf()) out.emplace_back(bvh.nodes[i].first, q.at_build[i]);
    std::sort(out.begin(), out.end());
    return out;
}

std::vector<std::array<uint8_t, sizeof(Node)>> leaf_bytes(const Bvh& bvh) {
    std::vector<std::array<uint8_t, sizeof(Node)>> out;
    for (const Node& n : bvh.nodes)
        if (n.is_leaf()) {
            out.emplace_back();
            std::memcpy(out.back().data(), &n, sizeof(Node));
        }
    std::sort(out.begin(), out.end());
    return out;
}

}  // namespace

TEST_CASE("a top treelet rebuild moves whole subtrees and keeps every prim slot", "[partial]") {
    size_t done = 0;
    for (TestMesh& tm : deforming_meshes()) {
        for (uint32_t units : {1u, 2u, 3u, 17u, 200u, 100000u}) {
            INFO(tm.name << ", " << units << " units");
            tm.mesh.current = tm.mesh.rest;
            Bvh bvh = build_bvh(tm.mesh);
            SubtreeQuality q;
            record_subtree_quality(bvh, q);
            deform(tm.mesh, 0.9f, 3);
            refit(bvh, tm.mesh);
            const Bvh before = bvh;
            const auto quality_before = leaves_with_quality(bvh, q);
            BuildWorkspace ws;
            const uint32_t got = rebuild_top_treelet(bvh, units, ws, q);
            const uint32_t leaves = uint32_t(leaf_bytes(before).size());
            if (got == 0) {
                CHECK(same_bits(bvh, before));
                CHECK(leaves_with_quality(bvh, q) == quality_before);
                continue;
            }
            ++done;
            CHECK(got == std::min(std::max(units, 2u), leaves));
            CHECK(compute_metrics(bvh).sah_cost < compute_metrics(before).sah_cost);
            const std::vector<Aabb> boxes = triangle_boxes(tm.mesh);
            CHECK(validate(bvh, boxes).empty());
            CHECK(bvh.nodes.size() == before.nodes.size());
            CHECK(bvh.prims == before.prims);
            CHECK(leaf_bytes(bvh) == leaf_bytes(before));
            CHECK(leaves_with_quality(bvh, q) == quality_before);
            CHECK(inexact_boxes(bvh, tm.mesh) == 0);
            CHECK(scattered_subtrees(bvh) == 0);
            deform(tm.mesh, 1.4f, 8);
            refit(bvh, tm.mesh);
            CHECK(inexact_boxes(bvh, tm.mesh) == 0);
        }
    }
    CHECK(done > 6);
}

TEST_CASE("partial rebuilds keep the SAH cost below refit alone's on a degrading mesh",
          "[partial]") {
    for (TestMesh& tm : deforming_meshes()) {
        INFO(tm.name);
        tm.mesh.current = tm.mesh.rest;
        Bvh refit_only = build_bvh(tm.mesh);
        Bvh partial = refit_only;
        SubtreeQuality q;
        q.min_prims = 32;
        record_subtree_quality(partial, q);
        BuildWorkspace ws;
        // A welded mesh twists, a soup's triangles fly apart: either degrades frame by frame.
        const float fly = tm.name.starts_with("soup") ? 1.f : 0.02f;
        for (int frame = 1; frame <= 6; ++frame) {
            deform(tm.mesh, 0.25f * float(frame), 3, fly);
            refit(refit_only, tm.mesh);
            refit(partial, tm.mesh);
            rebuild_degraded_subtrees(partial, triangle_boxes(tm.mesh), 1.2, {}, ws, q);
        }
        const double a = compute_metrics(refit_only).sah_cost;
        const double b = compute_metrics(partial).sah_cost;
        INFO("refit " << a << ", partial " << b << ", fresh "
                      << compute_metrics(build_bvh(tm.mesh)).sah_cost);
        CHECK(b < a);
    }
}

TEST_CASE("a partially rebuilt tree traces as brute force does in every instruction set",
          "[partial]") {
    for (TestMesh& tm : deforming_meshes()) {
        INFO(tm.name);
        tm.mesh.current = tm.mesh.rest;
        Bvh bvh = build_bvh(tm.mesh);
        SubtreeQuality q;
        q.min_prims = 32;
        q.top_units = 64;
        record_subtree_quality(bvh, q);
        BuildWorkspace ws;
        uint32_t rebuilt = 0, tops = 0;
        for (int frame = 1; frame <= 3; ++frame) {
            deform(tm.mesh, 0.3f * float(frame), 3);
            refit(bvh, tm.mesh);
            const SubtreeRebuildStats s =
                rebuild_degraded_subtrees(bvh, triangle_boxes(tm.mesh), 1.3, {}, ws, q);
            rebuilt += s.subtrees;
            tops += s.top_units > 0;
        }
        REQUIRE(rebuilt > 0);
        CHECK(tops > 0);
        const std::vector<Ray> rays = tracetest::awkward_rays(tm.mesh, 1500, 21);
        const tracetest::BruteForce bf(tm.mesh, rays);
        CHECK(bf.hits > 100);
        CHECK(tracetest::compare_with_brute_force(bvh, tm.mesh, rays, bf.closest, bf.any) == 0);
        const MeshTraceTree tree = make_trace_tree(bvh, tm.mesh);
        CHECK(tracetest::compare_with_brute_force(tree, rays, bf.closest, bf.any) == 0);
    }
}

namespace {

struct Run {
    Bvh bvh;
    std::vector<float> at_build;
    std::vector<uint32_t> rebuilt;
    uint32_t tops = 0;
};

Run partial_run(int threads) {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, threads);
    TriangleMesh mesh = make_triangle_soup(120000, 0.01f, 17);
    Run run;
    run.bvh = build_bvh(mesh);
    SubtreeQuality q;
    q.top_units = 256;
    record_subtree_quality(run.bvh, q);
    BuildWorkspace ws;
    for (int frame = 1; frame <= 3; ++frame) {
        deform(mesh, 0.1f * float(frame), 13);
        refit(run.bvh, mesh);
        const SubtreeRebuildStats s =
            rebuild_degraded_subtrees(run.bvh, triangle_boxes(mesh), 1.2, {}, ws, q);
        run.rebuilt.insert(run.rebuilt.end(), q.rebuilt.begin(), q.rebuilt.end());
        run.tops += s.top_units;
    }
    run.at_build = q.at_build;
    return run;
}

}  // namespace

TEST_CASE("partial rebuilds do not depend on the thread count", "[partial]") {
    const Run one = partial_run(1), two = partial_run(2);
    CHECK(!one.rebuilt.empty());
    CHECK(one.rebuilt == two.rebuilt);
    CHECK(one.tops == two.tops);
    CHECK(one.tops > 0);
    CHECK(same_bits(one.bvh, two.bvh));
    CHECK(one.at_build == two.at_build);
}

TEST_CASE("a growth factor below 1 or not finite is an input error", "[partial]") {
    TriangleMesh mesh = make_icosphere(2);
    Bvh bvh = build_bvh(mesh);
    SubtreeQuality q;
    record_subtree_quality(bvh, q);
    BuildWorkspace ws;
    const std::vector<Aabb> boxes = triangle_boxes(mesh);
    for (double g : {0.5, -1.0, std::nan(""), double(INFINITY)})
        CHECK_THROWS_AS(rebuild_degraded_subtrees(bvh, boxes, g, {}, ws, q), InputError);
    CHECK(rebuild_degraded_subtrees(bvh, boxes, 1.0, {}, ws, q).subtrees == 0);
}

namespace {

double ms_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// SAH cost of refit alone, refit then partial rebuild, and a fresh build, frame by frame, with
// the time of the partial rebuild and of the full build.
void measure_motion(const char* name, TriangleMesh mesh, const anim::DeformerList& motion,
                    double growth, uint32_t top_units) {
    const anim::RestInfo rest = anim::measure_rest(mesh.rest);
    mesh.current = mesh.rest;
    BuildWorkspace ws, fresh_ws;
    Bvh refit_only, partial, fresh;
    rebuild_bvh(refit_only, mesh, {}, ws);
    partial = refit_only;
    SubtreeQuality q;
    q.top_units = top_units;
    record_subtree_quality(partial, q);
    std::printf("%s: %zu triangles, growth %.2f, top units %u\n", name, mesh.triangle_count(),
                growth, top_units);
    std::printf(
        "frame  refit SAH  partial SAH  fresh SAH  partial ms  subtrees  prims  top units  build "
        "ms\n");
    for (int frame = 1; frame <= 8; ++frame) {
        anim::deform(mesh.rest, rest, motion, 0.125f * float(frame), mesh.current);
        refit(refit_only, mesh);
        refit(partial, mesh);
        const std::vector<Aabb> boxes = triangle_boxes(mesh);
        auto t0 = std::chrono::steady_clock::now();
        const SubtreeRebuildStats s = rebuild_degraded_subtrees(partial, boxes, growth, {}, ws, q);
        const double partial_ms = ms_since(t0);
        t0 = std::chrono::steady_clock::now();
        build_bvh(boxes, {}, fresh_ws, fresh);
        const double build_ms = ms_since(t0);
        std::printf("%5d  %9.1f  %11.1f  %9.1f  %10.1f  %8u  %6u  %9u  %8.1f\n", frame,
                    compute_metrics(refit_only).sah_cost, compute_metrics(partial).sah_cost,
                    compute_metrics(fresh).sah_cost, partial_ms, s.subtrees, s.prims, s.top_units,
                    build_ms);
    }
}

}  // namespace

// Not a test: the figures for docs/performance.md, run by name.
TEST_CASE("partial rebuild figures on a subdivided armadillo", "[.partial_figures]") {
    const std::string path = std::string(DEFORMRAY_SOURCE_DIR) + "/assets/meshes/armadillo.off";
    const TriangleMesh mesh = loop_subdivide(load_mesh(path), 2, path);
    const std::pair<double, uint32_t> runs[] = {{1.15, 0}, {1.3, 0}, {2.0, 0}, {1.3, 1024}};
    for (const auto& [growth, top_units] : runs) {
        anim::DeformerList twist;
        twist.push_back(anim::make_twist(
            {3.f / std::max(1e-3f, anim::measure_rest(mesh.rest).extent().y), 0.25f, 1}));
        measure_motion("twist", mesh, twist, growth, top_units);
        const TriangleMesh loose = anim::unweld(mesh);
        anim::DeformerList explode;
        anim::ExplodeParams p;
        p.speed = 0.2f * glm::length(anim::measure_rest(mesh.rest).extent());
        explode.push_back(anim::make_explode(p, loose));
        measure_motion("explode", loose, explode, growth, top_units);
    }
}
