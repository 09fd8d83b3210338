// Refit bounds equal rebuild bounds, bit for bit, for every node, under deformations of every
// kind; and the validator that says so can itself fail.
#include <tbb/global_control.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <cstring>
#include <functional>
#include <glm/gtc/constants.hpp>

#include "test_support.h"

using namespace dr;
using drtest::same_bits;

namespace {

struct NamedMesh {
    std::string name;
    TriangleMesh mesh;
    bool welded;
};

std::vector<NamedMesh> test_meshes() {
    std::vector<NamedMesh> out;
    out.push_back({"icosphere(3)", make_icosphere(3), true});
    out.push_back({"torus 40x20", make_torus(1.f, 0.35f, 40, 20), true});
    out.push_back({"box", make_box(2.f, 1.f, 0.5f), true});
    out.push_back({"soup 2000", make_triangle_soup(2000, 0.05f, 7), false});
    out.push_back({"unwelded icosphere(3)", drtest::unweld(make_icosphere(3)), false});
    return out;
}

using Deformer = std::function<void(TriangleMesh&)>;

struct NamedDeformer {
    std::string name;
    Deformer apply;  // writes mesh.current from mesh.rest
};

std::vector<NamedDeformer> deformers() {
    std::vector<NamedDeformer> out;
    out.push_back({"small noise", [](TriangleMesh& m) {
                       std::mt19937 rng(11);
                       std::normal_distribution<float> g(0.f, 1e-3f);
                       for (size_t i = 0; i < m.rest.size(); ++i)
                           m.current[i] = m.rest[i] + glm::vec3(g(rng), g(rng), g(rng));
                   }});
    out.push_back({"large sine wave", [](TriangleMesh& m) {
                       for (size_t i = 0; i < m.rest.size(); ++i) {
                           const glm::vec3 p = m.rest[i];
                           m.current[i] = {p.x * (1.f + 0.5f * std::sin(3.f * p.y)),
                                           p.y + 0.8f * std::sin(5.f * p.x + 2.f * p.z),
                                           p.z + 0.3f * std::cos(4.f * p.y)};
                       }
                   }});
    out.push_back({"twist", [](TriangleMesh& m) {
                       for (size_t i = 0; i < m.rest.size(); ++i) {
                           const glm::vec3 p = m.rest[i];
                           const float a = 3.f * p.y, c = std::cos(a), s = std::sin(a);
                           m.current[i] = {c * p.x - s * p.z, p.y, s * p.x + c * p.z};
                       }
                   }});
    // Per-triangle offsets: on an unwelded mesh the triangles fly apart rigidly; on a welded one
    // every vertex flies its own way (an explosion that stretches triangles).
    out.push_back({"fly apart", [](TriangleMesh& m) {
                       std::mt19937 rng(5);
                       std::uniform_real_distribution<float> u(-20.f, 20.f);
                       m.current = m.rest;
                       std::vector<uint8_t> moved(m.rest.size(), 0);
                       for (const glm::uvec3& t : m.indices) {
                           const glm::vec3 off(u(rng), u(rng), u(rng));
                           for (uint32_t v : {t.x, t.y, t.z})
                               if (!moved[v]) {
                                   m.current[v] += off;
                                   moved[v] = 1;
                               }
                       }
                   }});
    out.push_back({"collapse to a point", [](TriangleMesh& m) {
                       for (auto& p : m.current) p = glm::vec3(0.25f, -1.5f, 3.f);
                   }});
    // Signed zeros: half the vertices at -0.0, half at +0.0 on every axis (boxes must still be
    // bit-identical whatever the order of growth).
    out.push_back({"collapse to signed zeros", [](TriangleMesh& m) {
                       for (size_t i = 0; i < m.current.size(); ++i)
                           m.current[i] = (i % 2) ? glm::vec3(-0.f) : glm::vec3(0.f);
                   }});
    out.push_back({"flatten onto z = -0", [](TriangleMesh& m) {
                       for (size_t i = 0; i < m.rest.size(); ++i)
                           m.current[i] = {m.rest[i].x, m.rest[i].y, -0.f};
                   }});
    out.push_back({"huge scale", [](TriangleMesh& m) {
                       for (size_t i = 0; i < m.rest.size(); ++i) m.current[i] = m.rest[i] * 1e30f;
                   }});
    return out;
}

// Checks every node of a refit tree against the from-scratch oracle; returns the number of
// nodes whose box differs in any bit.
size_t count_inexact_nodes(const Bvh& bvh, const TriangleMesh& mesh) {
    size_t bad = 0;
    for (uint32_t i = 0; i < bvh.nodes.size(); ++i) {
        const Aabb oracle = drtest::subtree_box(bvh, mesh, i);
        if (!same_bits(bvh.nodes[i].box(), oracle)) {
            if (bad < 5)
                FAIL_CHECK("node " << i << ": refit " << drtest::describe(bvh.nodes[i].box())
                                   << " but from scratch " << drtest::describe(oracle));
            ++bad;
        }
    }
    return bad;
}

}  // namespace

TEST_CASE("refit bounds equal, bit for bit, the bounds recomputed over each subtree", "[refit]") {
    const auto defs = deformers();
    for (NamedMesh& nm : test_meshes()) {
        TriangleMesh& mesh = nm.mesh;
        for (const BuildOptions& opt : drtest::option_sets({1, 4, 8})) {
            mesh.current = mesh.rest;
            const Bvh rest_tree = build_bvh(mesh, opt);
            for (const NamedDeformer& d : defs) {
                INFO(nm.name << ", " << drtest::name_of(opt) << ", deformation: " << d.name);
                d.apply(mesh);
                Bvh bvh = rest_tree;
                refit(bvh, mesh);
                // The shape (and the primitive order) is kept.
                REQUIRE(bvh.nodes.size() == rest_tree.nodes.size());
                CHECK(bvh.prims == rest_tree.prims);
                bool shape_kept = true;
                for (size_t i = 0; i < bvh.nodes.size(); ++i)
                    shape_kept &= bvh.nodes[i].first == rest_tree.nodes[i].first &&
                                  bvh.nodes[i].count == rest_tree.nodes[i].count;
                CHECK(shape_kept);
                CHECK(count_inexact_nodes(bvh, mesh) == 0);
                CHECK(same_bits(bvh.bounds(), mesh.bounds()));
                // A fresh build over the deformed positions has the same root box.
                CHECK(same_bits(bvh.bounds(), build_bvh(mesh, opt).bounds()));
                const std::vector<Aabb> boxes = triangle_boxes(mesh);
                const std::vector<std::string> problems = validate(bvh, boxes);
                INFO((problems.empty() ? std::string() : problems.front()));
                CHECK(problems.empty());
            }
        }
    }
}

TEST_CASE("a chain of refits stays exact and refitting back to rest restores the built tree",
          "[refit]") {
    const auto defs = deformers();
    for (NamedMesh& nm : test_meshes()) {
        TriangleMesh& mesh = nm.mesh;
        for (const BuildOptions& opt : drtest::option_sets({1, 4, 8})) {
            INFO(nm.name << ", " << drtest::name_of(opt));
            mesh.current = mesh.rest;
            const Bvh built = build_bvh(mesh, opt);
            Bvh bvh = built;
            for (const NamedDeformer& d : defs) {
                d.apply(mesh);
                refit(bvh, mesh);
            }
            // After the last deformation of the chain the tree is exact for that pose.
            CHECK(count_inexact_nodes(bvh, mesh) == 0);
            mesh.current = mesh.rest;
            refit(bvh, mesh);
            REQUIRE(bvh.nodes.size() == built.nodes.size());
            CHECK(std::memcmp(bvh.nodes.data(), built.nodes.data(),
                              built.nodes.size() * sizeof(Node)) == 0);
        }
    }
}

namespace {

// The same tree laid out breadth-first: children still after parents, in sibling pairs, but a
// subtree's nodes no longer contiguous. Refit must stay exact on any layout the contract allows.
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

}  // namespace

TEST_CASE("refit of trees past the parallel threshold: builder layout and breadth-first layout",
          "[refit]") {
    TriangleMesh mesh = make_icosphere(6);  // 81920 triangles
    for (const BuildOptions& opt : drtest::option_sets({4})) {
        mesh.current = mesh.rest;
        const Bvh built = build_bvh(mesh, opt);
        REQUIRE(built.nodes.size() > refit_detail::kParallelNodes);
        const Bvh wide_first = breadth_first(built);
        REQUIRE(validate(wide_first, triangle_boxes(mesh)).empty());
        // The builder's layout takes the parallel path; in the breadth-first one subtrees are
        // not contiguous, which the plan's or the sweeps' checks catch, and one sweep follows.
        CHECK(refit_detail::Plan(built).ok);
        for (const NamedDeformer& d : deformers()) {
            INFO(drtest::name_of(opt) << ", deformation: " << d.name);
            d.apply(mesh);
            Bvh bvh = built, serial = built, other = wide_first;
            refit(bvh, mesh);
            {
                tbb::global_control one(tbb::global_control::max_allowed_parallelism, 1);
                refit(serial, mesh);
            }
            refit(other, mesh);
            CHECK(count_inexact_nodes(bvh, mesh) == 0);
            CHECK(count_inexact_nodes(other, mesh) == 0);
            CHECK(std::memcmp(bvh.nodes.data(), serial.nodes.data(),
                              bvh.nodes.size() * sizeof(Node)) == 0);
        }
    }
}

TEST_CASE("refit of a tree over a single triangle and over an empty tree", "[refit]") {
    TriangleMesh one = drtest::from_arrays({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 2}});
    Bvh bvh = build_bvh(one);
    REQUIRE(bvh.nodes.size() == 1);
    one.current = {{-1, 2, 3}, {4, -5, 6}, {7, 8, -9}};
    refit(bvh, one);
    const Aabb expect{{-1, -5, -9}, {7, 8, 6}};
    CHECK(same_bits(bvh.bounds(), expect));
    CHECK(validate(bvh, triangle_boxes(one)).empty());

    Bvh empty;
    refit(empty, one);  // nothing to do, must not touch memory
    CHECK(empty.nodes.empty());
}

TEST_CASE("validate reports broken trees", "[refit][build]") {
    TriangleMesh mesh = make_icosphere(2);  // 320 triangles
    BuildOptions opt;
    opt.leaf_size = 2;
    const Bvh good = build_bvh(mesh, opt);
    const std::vector<Aabb> boxes = triangle_boxes(mesh);
    REQUIRE(validate(good, boxes).empty());
    REQUIRE(good.nodes.size() > 8);

    // Some leaf and some interior node other than the root.
    uint32_t leaf = 0, interior = 0;
    for (uint32_t i = 1; i < good.nodes.size(); ++i) {
        if (good.nodes[i].is_leaf() && !leaf) leaf = i;
        if (!good.nodes[i].is_leaf() && !interior) interior = i;
    }
    REQUIRE(leaf > 0);
    REQUIRE(interior > 0);

    SECTION("a leaf box shrunk by one ulp") {
        Bvh bad = good;
        bad.nodes[leaf].max.x = std::nextafter(bad.nodes[leaf].max.x, -1e30f);
        CHECK_FALSE(validate(bad, boxes).empty());
    }
    SECTION("the root box shrunk") {
        Bvh bad = good;
        bad.nodes[0].min.y = std::nextafter(bad.nodes[0].min.y, 1e30f);
        CHECK_FALSE(validate(bad, boxes).empty());
    }
    SECTION("an interior box grown (contains everything but is not tight)") {
        Bvh bad = good;
        bad.nodes[interior].max.z += 0.5f;
        bad.nodes[0].max.z = std::max(bad.nodes[0].max.z, bad.nodes[interior].max.z);
        CHECK_FALSE(validate(bad, boxes).empty());
    }
    SECTION("a primitive duplicated (and so another one missing)") {
        Bvh bad = good;
        bad.prims[bad.nodes[leaf].first] = bad.prims[bad.nodes[leaf].first + 1];
        CHECK_FALSE(validate(bad, boxes).empty());
    }
    SECTION("a primitive duplicated with boxes kept consistent") {
        // Prims 0 and 1 swapped for 0 and 0, boxes recomputed so only the count is wrong.
        Bvh bad = good;
        for (uint32_t& p : bad.prims)
            if (p == 1) p = 0;
        TriangleMesh twin = mesh;
        twin.indices[1] = twin.indices[0];
        refit(bad, twin);
        std::vector<Aabb> twin_boxes = triangle_boxes(twin);
        const auto problems = validate(bad, twin_boxes);
        CHECK_FALSE(problems.empty());
    }
    SECTION("a primitive id out of range") {
        Bvh bad = good;
        bad.prims[0] = uint32_t(boxes.size());
        CHECK_FALSE(validate(bad, boxes).empty());
    }
    SECTION("a child index pointing before its parent") {
        Bvh bad = good;
        bad.nodes[interior].first = interior - 1;
        CHECK_FALSE(validate(bad, boxes).empty());
    }
    SECTION("a child index pointing at the node itself") {
        Bvh bad = good;
        bad.nodes[interior].first = interior;
        CHECK_FALSE(validate(bad, boxes).empty());
    }
    SECTION("a child index past the end of the array") {
        Bvh bad = good;
        bad.nodes[interior].first = uint32_t(bad.nodes.size() - 1);
        CHECK_FALSE(validate(bad, boxes).empty());
    }
    SECTION("a leaf range past the primitive array") {
        Bvh bad = good;
        bad.nodes[leaf].first = uint32_t(bad.prims.size());
        CHECK_FALSE(validate(bad, boxes).empty());
    }
    SECTION("stale boxes after the mesh moved") {
        TriangleMesh moved = mesh;
        for (auto& p : moved.current) p *= 1.5f;
        CHECK_FALSE(validate(good, triangle_boxes(moved)).empty());
    }
    SECTION("an empty tree over primitives") {
        CHECK_FALSE(validate(Bvh{}, boxes).empty());
        CHECK(validate(Bvh{}, std::span<const Aabb>{}).empty());
    }
    SECTION("max_problems caps the report") {
        TriangleMesh moved = mesh;
        for (auto& p : moved.current) p *= 1.5f;
        const auto problems = validate(good, triangle_boxes(moved), 3);
        CHECK(problems.size() == 3);
    }
}
