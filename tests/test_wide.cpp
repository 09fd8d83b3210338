// The wide trace tree derived from the binary tree (trace/wide_bvh.h): it holds every leaf of the
// binary tree exactly once, each slot's box is its source node's box bit for bit (after a build and
// after refits, checked against boxes recomputed from the triangles), and the vertices gathered
// in leaf order are the mesh's; its wide nodes' summed area is the least of any wide tree of the
// binary one (against every frontier, enumerated). Rays through it are checked against brute
// force in test_traverse.cpp.
#include <tbb/global_control.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <limits>
#include <map>

#include "test_support.h"

using namespace dr;

namespace {

dr::Aabb slot_box(const WideNode& n, int k) {
    dr::Aabb b;
    for (int a = 0; a < 3; ++a) {
        b.min[a] = n.lo[a][k];
        b.max[a] = n.hi[a][k];
    }
    return b;
}

// The packets of binary leaf `b` from packet `first`: its triangles in leaf order with their
// current vertices, unused lanes zero.
template <class Fail>
void check_packets(const MeshTraceTree& tree, uint32_t first, const Bvh& bvh,
                   const TriangleMesh& mesh, const Node& b, std::vector<int>& uses, Fail& fail) {
    for (uint32_t j = 0; j < packets_for(b.count) * kPacketLanes; ++j) {
        const TrianglePacket& p = tree.packets[first + j / kPacketLanes];
        if (j % kPacketLanes == 0) ++uses[first + j / kPacketLanes];
        const int lane = int(j % kPacketLanes);
        std::vector<glm::vec3> got{p.vertex(0, lane), p.vertex(1, lane), p.vertex(2, lane)};
        std::vector<glm::vec3> expect(3, glm::vec3(0.f));
        uint32_t id = 0;
        if (j < b.count) {
            id = bvh.prims[b.first + j];
            const glm::uvec3 t = mesh.indices[id];
            expect = {mesh.current[t.x], mesh.current[t.y], mesh.current[t.z]};
        }
        if (p.prim[lane] != id || drtest::bit_differences(got, expect) != 0)
            fail("packet " + std::to_string(first + j / kPacketLanes) + " lane " +
                 std::to_string(lane) + " differs from the leaf's triangle");
    }
}

// Every rule of the derivation, against the binary tree and boxes recomputed from the triangles
// (drtest::subtree_box). Returns the number of broken rules; the first few are reported.
size_t check_trace_tree(const MeshTraceTree& tree, const Bvh& bvh, const TriangleMesh& mesh) {
    size_t bad = 0;
    auto fail = [&](const std::string& what) {
        if (bad++ < 5) FAIL_CHECK(what);
    };
    const WideBvh& w = tree.wide;
    if (w.slot_of.size() != bvh.nodes.size()) fail("slot_of has the wrong size");
    // Inverted: the binary node of every wide slot, each slot claimed at most once.
    std::vector<uint32_t> source(w.nodes.size() * kWidth, kNoSource);
    for (uint32_t b = 0; b < w.slot_of.size(); ++b) {
        const uint32_t s = w.slot_of[b];
        if (s == kNoSource) continue;
        if (s >= source.size() || source[s] != kNoSource)
            fail("binary node " + std::to_string(b) + " has a bad or shared slot");
        else
            source[s] = b;
    }
    std::vector<int> packet_uses(tree.packets.size(), 0);
    if (!drtest::same_bits(w.root_box, bvh.nodes[0].box())) fail("root box differs");
    std::map<uint32_t, int> leaves_seen;  // binary leaf -> times it is a wide slot
    std::vector<int> referenced(w.nodes.size(), 0);
    for (uint32_t i = 0; i < w.nodes.size(); ++i) {
        const WideNode& n = w.nodes[i];
        for (int k = 0; k < kWidth; ++k) {
            const std::string at = "node " + std::to_string(i) + " slot " + std::to_string(k);
            const uint32_t s = source[size_t(i) * kWidth + k];
            if (s == kNoSource) {
                if (!slot_box(n, k).empty()) fail(at + ": unused slot with a box");
                if (n.count[k] != 0) fail(at + ": unused slot with primitives");
                continue;
            }
            const Node& b = bvh.nodes[s];
            if (!drtest::same_bits(slot_box(n, k), b.box()))
                fail(at + ": box differs from binary node " + std::to_string(s));
            if (!drtest::same_bits(slot_box(n, k), drtest::subtree_box(bvh, mesh, s)))
                fail(at + ": box differs from its triangles' " + drtest::describe(slot_box(n, k)));
            if (b.is_leaf()) {
                ++leaves_seen[s];
                if (n.count[k] != b.count)
                    fail(at + ": leaf count differs from binary node " + std::to_string(s));
                else if (size_t(n.first[k]) + packets_for(b.count) > tree.packets.size())
                    fail(at + ": packets past the end");
                else
                    check_packets(tree, n.first[k], bvh, mesh, b, packet_uses, fail);
            } else if (n.count[k] != 0 || n.first[k] <= i || n.first[k] >= w.nodes.size()) {
                fail(at + ": interior slot does not point to a later wide node");
            } else {
                ++referenced[n.first[k]];
                if (source[size_t(n.first[k]) * kWidth] == kNoSource)
                    fail(at + ": its wide node is empty");
            }
        }
    }
    size_t binary_leaves = 0;
    for (uint32_t i = 0; i < bvh.nodes.size(); ++i) {
        if (!bvh.nodes[i].is_leaf()) continue;
        ++binary_leaves;
        if (leaves_seen[i] != 1)
            fail("binary leaf " + std::to_string(i) + " is a wide slot " +
                 std::to_string(leaves_seen[i]) + " times");
    }
    if (leaves_seen.size() != binary_leaves) fail("a wide leaf slot is no binary leaf");
    for (uint32_t i = 1; i < w.nodes.size(); ++i)
        if (referenced[i] != 1) fail("wide node " + std::to_string(i) + " referenced wrongly");
    for (size_t i = 0; i < packet_uses.size(); ++i)
        if (packet_uses[i] != 1) fail("packet " + std::to_string(i) + " is not one leaf's");
    return bad;
}

void wave(TriangleMesh& m, float phase) {
    for (size_t i = 0; i < m.rest.size(); ++i) {
        const glm::vec3 p = m.rest[i];
        m.current[i] = p + glm::vec3(0.2f * std::sin(3.f * p.y + phase), 0.1f * p.x * phase,
                                     0.3f * std::cos(5.f * p.x - phase));
    }
}

}  // namespace

TEST_CASE("wide tree: every binary leaf once, slot boxes equal their sources bit for bit",
          "[wide]") {
    std::vector<std::pair<std::string, TriangleMesh>> meshes;
    meshes.emplace_back("one triangle",
                        drtest::from_arrays({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 2}}));
    meshes.emplace_back("box", make_box(1.f, 2.f, 3.f));
    meshes.emplace_back("icosphere(3)", make_icosphere(3));
    meshes.emplace_back("soup 3000", make_triangle_soup(3000, 0.05f, 9));
    for (auto& [name, mesh] : meshes)
        for (const BuildOptions& o : drtest::option_sets({1, 3, 8})) {
            INFO(name << ", " << drtest::name_of(o));
            mesh.current = mesh.rest;
            const Bvh bvh = build_bvh(mesh, o);
            const MeshTraceTree tree = make_trace_tree(bvh, mesh);
            CHECK(check_trace_tree(tree, bvh, mesh) == 0);
            // Wide means wide: far fewer nodes than the binary tree's interior nodes.
            if (bvh.nodes.size() > 64) CHECK(tree.wide.nodes.size() * 2 < bvh.nodes.size());
        }
}

TEST_CASE("wide tree: refit with the binary tree, boxes and vertices equal a plain refit's",
          "[wide]") {
    for (const BuildOptions& o : drtest::option_sets({2, 4})) {
        INFO(drtest::name_of(o));
        TriangleMesh mesh = make_torus(1.f, 0.3f, 40, 20);
        Bvh bvh = build_bvh(mesh, o);
        MeshTraceTree tree = make_trace_tree(bvh, mesh);
        const std::vector<WideNode> at_rest = tree.wide.nodes;
        for (int frame = 1; frame <= 4; ++frame) {
            INFO("frame " << frame);
            wave(mesh, 0.7f * float(frame));
            Bvh plain = bvh;
            refit(plain, mesh);
            refit_mesh_tree(bvh, tree, mesh);
            CHECK(drtest::same_bits(bvh, plain));
            CHECK(check_trace_tree(tree, bvh, mesh) == 0);
        }
        // The refresh did change the boxes (the test above is not vacuous).
        CHECK(std::memcmp(at_rest.data(), tree.wide.nodes.data(),
                          at_rest.size() * sizeof(WideNode)) != 0);
    }
}

// The refit's gather bounds each triangle in SSE lanes; the plain refit, through
// mesh.triangle_bounds, in scalar code. Both must make the same choice for every pair of values,
// also where min and max are not symmetric: zeros of either sign, infinities and NaN.
TEST_CASE("wide tree: refit boxes keep the scalar choices for signed zeros, infinities and NaN",
          "[wide]") {
    TriangleMesh mesh = make_triangle_soup(600, 0.2f, 11);
    Bvh bvh = build_bvh(mesh, {});
    MeshTraceTree tree = make_trace_tree(bvh, mesh);
    const float inf = std::numeric_limits<float>::infinity();
    const float specials[] = {-0.f, 0.f, inf, -inf, std::numeric_limits<float>::quiet_NaN()};
    std::mt19937 rng(5);
    for (glm::vec3& p : mesh.current)
        for (int a = 0; a < 3; ++a)
            if (rng() % 3 == 0) p[a] = specials[rng() % std::size(specials)];
    Bvh plain = bvh;
    refit(plain, mesh);
    refit_mesh_tree(bvh, tree, mesh);
    CHECK(drtest::same_bits(bvh, plain));
    // The scalar choice keeps NaN out of every box (it is never the value kept) and maps -0 to +0,
    // and the leaves do meet such values: a choice made the other way round shows.
    size_t infinite = 0, bad = 0;
    for (const Node& n : plain.nodes)
        for (int a = 0; a < 3; ++a) {
            const float lo = n.box().min[a], hi = n.box().max[a];
            infinite += std::isinf(lo) || std::isinf(hi);
            bad += std::isnan(lo) || std::isnan(hi) || (lo == 0.f && std::signbit(lo)) ||
                   (hi == 0.f && std::signbit(hi));
        }
    CHECK(infinite > 100);
    CHECK(bad == 0);
}

TEST_CASE("wide tree: collapse and refit give the same bits on one thread and on all", "[wide]") {
    // Large enough for the parallel paths: marking tasks, fill chunks and refit subtrees.
    TriangleMesh mesh = make_triangle_soup(120000, 0.01f, 4);
    Bvh bvh = build_bvh(mesh, {});
    auto collapse_and_refit = [&](int threads) {
        tbb::global_control gc(tbb::global_control::max_allowed_parallelism, size_t(threads));
        Bvh b = bvh;
        MeshTraceTree tree = make_trace_tree(b, mesh);
        wave(mesh, 1.3f);
        refit_mesh_tree(b, tree, mesh);
        mesh.current = mesh.rest;
        return std::make_pair(b, tree);
    };
    const auto [bvh1, one] = collapse_and_refit(1);
    const auto [bvhn, all] = collapse_and_refit(8);
    CHECK(drtest::same_bits(bvh1, bvhn));
    REQUIRE(one.wide.nodes.size() == all.wide.nodes.size());
    CHECK(std::memcmp(one.wide.nodes.data(), all.wide.nodes.data(),
                      one.wide.nodes.size() * sizeof(WideNode)) == 0);
    CHECK(one.wide.slot_of == all.wide.slot_of);
    REQUIRE(one.packets.size() == all.packets.size());
    CHECK(std::memcmp(one.packets.data(), all.packets.data(),
                      one.packets.size() * sizeof(TrianglePacket)) == 0);
    wave(mesh, 1.3f);
    CHECK(check_trace_tree(all, bvhn, mesh) == 0);
}

namespace {

// Every frontier of at most kWidth slots of binary node n's subtree: {n}, or a frontier of each
// child side by side. Brute force, for small trees.
std::vector<std::vector<uint32_t>> frontiers(const Bvh& bvh, uint32_t n) {
    std::vector<std::vector<uint32_t>> all{{n}};
    if (bvh.nodes[n].is_leaf()) return all;
    const uint32_t c = bvh.nodes[n].first;
    const auto left = frontiers(bvh, c), right = frontiers(bvh, c + 1);
    for (const auto& a : left)
        for (const auto& b : right) {
            if (a.size() + b.size() > size_t(kWidth)) continue;
            all.push_back(a);
            all.back().insert(all.back().end(), b.begin(), b.end());
        }
    return all;
}

// The least summed surface area of the wide nodes of any wide tree of the subtree at n, with n's
// own wide node: over every frontier of n's children, each interior slot its own best.
double best_wide_area(const Bvh& bvh, uint32_t n, std::map<uint32_t, double>& memo) {
    if (auto it = memo.find(n); it != memo.end()) return it->second;
    double best = std::numeric_limits<double>::infinity();
    for (const auto& f : frontiers(bvh, n)) {
        if (f.size() == 1 && f[0] == n) continue;  // a wide node opens its binary node
        double sum = 0;
        for (uint32_t s : f)
            if (!bvh.nodes[s].is_leaf()) sum += best_wide_area(bvh, s, memo);
        best = std::min(best, sum);
    }
    return memo[n] = double(bvh.nodes[n].box().area()) + best;
}

// The summed surface area of a wide tree's nodes: the root's box and every interior slot's.
double wide_area(const WideBvh& w) {
    double sum = double(w.root_box.area());
    for (const WideNode& n : w.nodes)
        for (int k = 0; k < kWidth; ++k)
            if (n.count[k] == 0 && !slot_box(n, k).empty()) sum += double(slot_box(n, k).area());
    return sum;
}

}  // namespace

TEST_CASE("wide tree: its nodes' summed area is the least of any wide tree (brute force)",
          "[wide]") {
    for (int seed = 1; seed <= 6; ++seed)
        for (int leaf_size : {1, 2}) {
            const TriangleMesh mesh =
                make_triangle_soup(uint32_t(24 + 7 * seed), 0.2f, uint32_t(seed));
            BuildOptions o;
            o.leaf_size = leaf_size;
            const Bvh bvh = build_bvh(mesh, o);
            INFO("seed " << seed << ", leaf size " << leaf_size << ", " << bvh.nodes.size()
                         << " binary nodes");
            const MeshTraceTree tree = make_trace_tree(bvh, mesh);
            REQUIRE(check_trace_tree(tree, bvh, mesh) == 0);
            std::map<uint32_t, double> memo;
            const double best = best_wide_area(bvh, 0, memo);
            CHECK(wide_area(tree.wide) == Approx(best).epsilon(1e-5));
            // Not vacuous: a wide node per binary interior node costs more.
            double every_node = 0;
            for (const Node& n : bvh.nodes)
                if (!n.is_leaf()) every_node += double(n.box().area());
            CHECK(best < every_node);
        }
}
