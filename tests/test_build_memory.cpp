// The build's memory. The binary tree is written straight into its node array, in the order that
// a layout with a fixed slot range per subtree squeezed of its gaps gives (recomputed here from
// the tree's shape alone), from the mesh without an array of triangle boxes, and comes out the same
// for any thread count, workspace and source of boxes. A workspace's first build gives its memory
// back, later builds keep it; the trace tree keeps no scratch. The hidden test [memory-table]
// prints what a mesh's trees hold per triangle.
#include <tbb/task_arena.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <numeric>

#include "bvh/mesh_bvh.h"
#include "bvh/metrics.h"
#include "test_support.h"
#include "trace/mesh_trace_tree.h"

using namespace dr;

namespace {

template <class T>
size_t bytes(const std::vector<T>& v) {
    return v.capacity() * sizeof(T);
}

size_t workspace_bytes(const BuildWorkspace& w) {
    return bytes(w.refs) + bytes(w.slots) + bytes(w.used) + bytes(w.remap) + bytes(w.boxes) +
           bytes(w.keys) + bytes(w.key_swap) + bytes(w.digit_counts) + bytes(w.leaves_before);
}

size_t mesh_bytes(const TriangleMesh& m) {
    return bytes(m.rest) + bytes(m.current) + bytes(m.indices);
}

size_t tree_bytes(const Bvh& b) {
    return bytes(b.nodes) + bytes(b.prims);
}

size_t trace_bytes(const MeshTraceTree& t) {
    return bytes(t.wide.nodes) + bytes(t.wide.slot_of) + bytes(t.packets) + bytes(t.leaf_tris);
}

bool same_tree(const Bvh& a, const Bvh& b) {
    return a.nodes.size() == b.nodes.size() && a.prims == b.prims &&
           std::memcmp(a.nodes.data(), b.nodes.data(), a.nodes.size() * sizeof(Node)) == 0;
}

// A torus of 2 nu nv triangles: large enough for the builder's parallel paths.
TriangleMesh torus(uint32_t nu, uint32_t nv) {
    return make_torus(1.f, 0.3f, nu, nv);
}

// Where each node lands in a layout of fixed slot ranges: the root in slot 0, a node whose slot
// range for descendants starts at d has its children in slots d and d + 1, the first child's
// descendants from d + 2 and the second's from d + 2 n1 (n1: the first child's primitives; a
// subtree of n primitives has at most 2 n - 1 nodes). Squeezing out the gaps keeps slot order.
std::vector<uint64_t> fixed_slots(const Bvh& bvh) {
    const size_t n = bvh.nodes.size();
    std::vector<uint64_t> prims(n), slot(n), desc(n);
    for (size_t i = n; i-- > 0;) {
        const Node& node = bvh.nodes[i];
        prims[i] = node.is_leaf() ? node.count : prims[node.first] + prims[node.first + 1];
    }
    slot[0] = 0;
    desc[0] = 1;
    for (size_t i = 0; i < n; ++i) {
        const Node& node = bvh.nodes[i];
        if (node.is_leaf()) continue;
        const uint32_t a = node.first, b = node.first + 1;
        slot[a] = desc[i];
        slot[b] = desc[i] + 1;
        desc[a] = desc[i] + 2;
        desc[b] = desc[i] + 2 * prims[a];
    }
    return slot;
}

// The bound on what a mesh's binary and trace trees hold, from the binary tree's leaf count L
// over T triangles: 2L - 1 nodes and as many wide slot numbers, T primitive ids and index
// triples, at most L - 1 wide nodes (each takes its own interior binary node; one for a lone
// leaf), and at most L + T / 8 packets (each leaf rounds its triangles up to a multiple of eight).
size_t held_bound(const Bvh& bvh) {
    size_t leaves = 0;
    for (const Node& node : bvh.nodes) leaves += node.is_leaf();
    const size_t t = bvh.prims.size();
    return (2 * leaves - 1) * (sizeof(Node) + sizeof(uint32_t)) + t * sizeof(uint32_t) +
           t * sizeof(glm::uvec3) + std::max<size_t>(1, leaves - 1) * sizeof(WideNode) +
           (leaves + t / kPacketLanes) * sizeof(TrianglePacket);
}

BuildOptions with(SplitStrategy s, int leaf) {
    BuildOptions o;
    o.strategy = s;
    o.leaf_size = leaf;
    return o;
}

}  // namespace

TEST_CASE("build memory: the node order is the squeezed fixed-slot layout", "[build]") {
    const TriangleMesh big = torus(300, 200);
    const TriangleMesh soup = make_triangle_soup(50000, 0.05f, 11);
    for (const TriangleMesh* m : {&big, &soup})
        for (const BuildOptions& o : drtest::option_sets({1, 4, 16})) {
            INFO(m->triangle_count() << " triangles, " << drtest::name_of(o));
            const Bvh bvh = build_bvh(*m, o);
            REQUIRE(validate(bvh, triangle_boxes(*m)).empty());
            const std::vector<uint64_t> slot = fixed_slots(bvh);
            CHECK(std::is_sorted(slot.begin(), slot.end()));
            CHECK(std::adjacent_find(slot.begin(), slot.end()) == slot.end());
            CHECK(slot.back() < 2 * m->triangle_count() - 1);
        }
}

TEST_CASE("build memory: one tree from any thread count, workspace and source of boxes",
          "[build]") {
    const TriangleMesh m = torus(300, 200);  // 120000 triangles
    const std::vector<Aabb> boxes = triangle_boxes(m);
    BuildWorkspace reused;
    Bvh reused_tree;
    const TriangleMesh small = make_triangle_soup(3000, 0.05f, 5);
    for (const BuildOptions& o : drtest::option_sets({1, 16})) {
        INFO(drtest::name_of(o));
        Bvh from_boxes;
        BuildWorkspace fresh;
        build_bvh(boxes, o, fresh, from_boxes);
        for (int threads : {1, 2, 4}) {
            INFO(threads << " threads");
            Bvh from_mesh;
            BuildWorkspace ws;
            tbb::task_arena(threads).execute([&] { rebuild_bvh(from_mesh, m, o, ws); });
            CHECK(same_tree(from_mesh, from_boxes));
        }
        // Through a workspace and a tree that served other sizes before.
        rebuild_bvh(reused_tree, small, o, reused);
        rebuild_bvh(reused_tree, m, o, reused);
        CHECK(same_tree(reused_tree, from_boxes));
    }
    const BuildOptions lbvh = with(SplitStrategy::lbvh, 8);
    Bvh a, b;
    BuildWorkspace wa, wb;
    rebuild_bvh(a, m, lbvh, wa);
    build_bvh(boxes, lbvh, wb, b);
    CHECK(same_tree(a, b));
}

TEST_CASE("build memory: a first build gives the workspace back, later builds keep it", "[build]") {
    const TriangleMesh m = torus(200, 150);
    const size_t n = m.triangle_count();
    for (const SplitStrategy s : {SplitStrategy::sah, SplitStrategy::midpoint}) {
        INFO(to_string(s));
        BuildWorkspace ws;
        Bvh bvh;
        rebuild_bvh(bvh, m, with(s, 16), ws);
        CHECK(workspace_bytes(ws) == 0);
        CHECK(bvh.nodes.capacity() == bvh.nodes.size());
        CHECK(bvh.prims.capacity() == n);
        // The second build: the references alone, nothing for node slots or boxes.
        rebuild_bvh(bvh, m, with(s, 16), ws);
        CHECK(workspace_bytes(ws) == n * sizeof(PrimRef));
        const std::vector<const void*> before = {ws.refs.data(), bvh.nodes.data(),
                                                 bvh.prims.data()};
        rebuild_bvh(bvh, m, with(s, 16), ws);
        CHECK(before ==
              std::vector<const void*>{ws.refs.data(), bvh.nodes.data(), bvh.prims.data()});
        CHECK(workspace_bytes(ws) == n * sizeof(PrimRef));
    }
}

TEST_CASE("build memory: the trees hold no more than their derived sizes", "[build]") {
    const TriangleMesh donut = torus(250, 120);
    const TriangleMesh soup = make_triangle_soup(40000, 0.05f, 3);
    for (const TriangleMesh* m : {&donut, &soup})
        for (const BuildOptions& o : drtest::option_sets({1, 4, 16})) {
            INFO(m->triangle_count() << " triangles, " << drtest::name_of(o));
            BuildWorkspace ws;
            Bvh bvh;
            rebuild_bvh(bvh, *m, o, ws);
            const MeshTraceTree tree = make_trace_tree(bvh, *m);
            uint32_t packets = 0;
            for (const Node& node : bvh.nodes)
                if (node.is_leaf()) packets += packets_for(node.count);
            CHECK(tree.packets.size() == packets);
            CHECK(tree.wide.slot_of.size() == bvh.nodes.size());
            CHECK(tree.leaf_tris.size() == m->triangle_count());
            CHECK(tree_bytes(bvh) + trace_bytes(tree) <= held_bound(bvh));
            CHECK(workspace_bytes(ws) == 0);
        }
}

TEST_CASE("build memory: a trace tree remade in place equals a fresh one", "[build]") {
    TriangleMesh m = torus(200, 100);
    const TriangleMesh other = make_triangle_soup(9000, 0.05f, 2);
    MeshTraceTree reused = make_trace_tree(build_bvh(other), other);
    for (const BuildOptions& o : drtest::option_sets({4, 16})) {
        INFO(drtest::name_of(o));
        const Bvh bvh = build_bvh(m, o);
        remake_trace_tree(reused, bvh, m);
        const MeshTraceTree fresh = make_trace_tree(bvh, m);
        REQUIRE(reused.wide.nodes.size() == fresh.wide.nodes.size());
        REQUIRE(reused.packets.size() == fresh.packets.size());
        CHECK(std::memcmp(reused.wide.nodes.data(), fresh.wide.nodes.data(),
                          fresh.wide.nodes.size() * sizeof(WideNode)) == 0);
        CHECK(std::memcmp(reused.packets.data(), fresh.packets.data(),
                          fresh.packets.size() * sizeof(TrianglePacket)) == 0);
        CHECK(reused.wide.slot_of == fresh.wide.slot_of);
        CHECK(reused.leaf_tris == fresh.leaf_tris);
    }
}

TEST_CASE("build memory: a rebuild of both trees borrows the packets' memory, to the same trees",
          "[build]") {
    TriangleMesh m = torus(220, 90);
    const TriangleMesh larger = torus(600, 300);
    for (const BuildOptions& o : drtest::option_sets({4, 16})) {
        INFO(drtest::name_of(o));
        BuildWorkspace ws;
        Bvh bvh;
        MeshTraceTree trace;
        auto check_fresh = [&](const TriangleMesh& mesh) {
            const Bvh fresh = build_bvh(mesh, o);
            const MeshTraceTree fresh_trace = make_trace_tree(fresh, mesh);
            CHECK(same_tree(bvh, fresh));
            REQUIRE(trace.packets.size() == fresh_trace.packets.size());
            CHECK(std::memcmp(trace.packets.data(), fresh_trace.packets.data(),
                              fresh_trace.packets.size() * sizeof(TrianglePacket)) == 0);
            CHECK(std::memcmp(trace.wide.nodes.data(), fresh_trace.wide.nodes.data(),
                              fresh_trace.wide.nodes.size() * sizeof(WideNode)) == 0);
            CHECK(trace.leaf_tris == fresh_trace.leaf_tris);
            CHECK(trace.id != 0);
            CHECK(ws.lent.empty());
        };
        for (int k = 0; k < 4; ++k) {
            // A new pose each time, so that every rebuild makes another tree.
            for (glm::vec3& p : m.current) p.y += 0.3f * std::sin(2.f * p.x + float(k));
            rebuild_mesh_tree(bvh, trace, m, o, ws);
            check_fresh(m);
            // Once the trees exist, the references live in the packets' memory: the workspace
            // keeps none of its own (the midpoint and SAH builders need nothing else).
            if (k > 0) CHECK(workspace_bytes(ws) == 0);
        }
        // More triangles than the packets can lend memory for: the workspace's own references.
        const size_t lendable = trace.packets.capacity() * sizeof(TrianglePacket) / sizeof(PrimRef);
        REQUIRE(lendable < larger.triangle_count());
        rebuild_mesh_tree(bvh, trace, larger, o, ws);
        check_fresh(larger);
        CHECK(ws.refs.capacity() >= larger.triangle_count());
    }
}

// Not run by default: prints, per triangle, what a million-triangle torus's mesh, binary tree,
// trace tree and build workspace hold (vector capacities) after a first and a second build.
TEST_CASE("build memory: bytes per triangle held", "[.][memory-table]") {
    const TriangleMesh m = torus(1291, 387);
    const double n = double(m.triangle_count());
    BuildWorkspace ws;
    Bvh bvh;
    MeshTraceTree tree;
    for (int build = 1; build <= 2; ++build) {
        rebuild_bvh(bvh, m, BuildOptions{}, ws);
        const size_t at_build_end = workspace_bytes(ws);
        remake_trace_tree(tree, bvh, m);
        std::printf("build %d over %.0f triangles, bytes per triangle:\n", build, n);
        const std::pair<const char*, size_t> rows[] = {
            {"mesh", mesh_bytes(m)},
            {"binary nodes", bytes(bvh.nodes)},
            {"binary prims", bytes(bvh.prims)},
            {"wide nodes", bytes(tree.wide.nodes)},
            {"slot_of", bytes(tree.wide.slot_of)},
            {"packets", bytes(tree.packets)},
            {"leaf_tris", bytes(tree.leaf_tris)},
            {"workspace refs (during the build)", m.triangle_count() * sizeof(PrimRef)},
            {"workspace after the build", at_build_end},
        };
        for (const auto& [name, b] : rows) std::printf("  %-36s %7.2f\n", name, double(b) / n);
        std::printf("  %-36s %7.2f\n", "held with the trace tree",
                    double(mesh_bytes(m) + tree_bytes(bvh) + trace_bytes(tree) + at_build_end) / n);
    }
    CHECK(workspace_bytes(ws) == m.triangle_count() * sizeof(PrimRef));
}
