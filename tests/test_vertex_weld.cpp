// Welding imported vertices: copies that agree in everything that moves them become one vertex,
// numbered in order of first use, triangles renumbered in place; copies that differ in any frame
// or in their weights stay apart.
#include <catch2/catch.hpp>

#include "io/vertex_weld.h"

using namespace dr;

namespace {

// Two triangles of a unit square, split at the diagonal as an importer splits at a seam:
// vertices 3 and 4 repeat vertices 2 and 1.
TriangleMesh split_square() {
    TriangleMesh m;
    m.rest = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 1, 0}, {1, 0, 0}, {1, 1, 0}};
    m.indices = {{0, 1, 2}, {3, 4, 5}};
    return m;
}

anim::VertexWeights bound_to(uint32_t joint) {
    anim::VertexWeights w;
    w.joint = glm::uvec4(joint, 0, 0, 0);
    w.weight = glm::vec4(1, 0, 0, 0);
    return w;
}

}  // namespace

TEST_CASE("welding merges vertices that move alike and keeps the rest apart", "[weld]") {
    SECTION("equal rest positions merge; order of first use and triangle order are kept") {
        TriangleMesh m = split_square();
        std::vector<anim::VertexWeights> none;
        weld_vertices(m, none);
        CHECK(m.rest == std::vector<glm::vec3>{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}});
        CHECK(m.indices == std::vector<glm::uvec3>{{0, 1, 2}, {2, 1, 3}});
        CHECK(none.empty());
    }
    SECTION("copies that part in one keyframe stay apart; every shape is compacted alike") {
        TriangleMesh m = split_square();
        std::vector<std::vector<glm::vec3>> shapes{m.rest, m.rest};
        shapes[1][3] += glm::vec3(0, 0, 1);  // vertex 3 leaves vertex 2 in keyframe 1
        std::vector<anim::VertexWeights> none;
        weld_vertices(m, none, &shapes);
        REQUIRE(m.rest.size() == 5);
        CHECK(m.indices == std::vector<glm::uvec3>{{0, 1, 2}, {3, 1, 4}});
        for (const auto& s : shapes) REQUIRE(s.size() == 5);
        CHECK(shapes[0][3] == glm::vec3(0, 1, 0));
        CHECK(shapes[1][3] == glm::vec3(0, 1, 1));
        CHECK(shapes[1][2] == glm::vec3(0, 1, 0));
    }
    SECTION("copies bound to other joints stay apart; weights are compacted with the vertices") {
        TriangleMesh m = split_square();
        std::vector<anim::VertexWeights> weights{bound_to(0), bound_to(1), bound_to(2),
                                                 bound_to(2), bound_to(7), bound_to(5)};
        weld_vertices(m, weights);
        REQUIRE(m.rest.size() == 5);  // 3 joins 2; 4 is bound elsewhere than 1
        CHECK(m.indices == std::vector<glm::uvec3>{{0, 1, 2}, {2, 3, 4}});
        REQUIRE(weights.size() == 5);
        CHECK(weights[2].joint.x == 2);
        CHECK(weights[3].joint.x == 7);
        CHECK(weights[4].joint.x == 5);
    }
}
