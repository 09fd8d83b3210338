// Topology changes in mesh sequences as update_scene sees them: a frame whose mesh is not the
// same topology as the last one's (TriangleMesh::same_topology: the same faces and the same
// vertex count) rebuilds the tree and remakes the per-vertex data, even when the faces are equal.
#include <catch2/catch.hpp>
#include <functional>
#include <glm/glm.hpp>

#include "bvh/metrics.h"
#include "policy/policy.h"
#include "scene/frame_update.h"
#include "test_support.h"

using namespace dr;

namespace {

// A welded 4 x 4 vertex sheet rippled by the frame, with `extra` unreferenced vertices after the
// grid's (so the faces are the same whatever `extra` is).
TriangleMesh sheet(int frame, uint32_t extra) {
    TriangleMesh m = make_plane(1, 1, 3, 3);
    for (glm::vec3& p : m.rest) p.z = 0.1f * float(frame) * std::sin(3.f * p.x + float(frame));
    for (uint32_t k = 0; k < extra; ++k) m.rest.push_back({0.5f, 0.5f, 0.5f + float(k)});
    m.current = m.rest;
    return m;
}

Scene sequence_scene(const std::function<TriangleMesh(int)>& source) {
    Scene s;
    MeshObject obj;
    obj.name = "sheet";
    obj.mesh = source(0);
    obj.frame_source = source;
    prepare_mesh_object(obj);
    s.meshes.push_back(std::move(obj));
    Instance inst;
    set_transform(inst, glm::mat4(1));
    s.instances.push_back(inst);
    return s;
}

// The smooth normals of `m`, computed here: each vertex's area-weighted face normals summed in
// face order and normalised; a vertex on no face gets +y.
std::vector<glm::vec3> expected_normals(const TriangleMesh& m) {
    std::vector<glm::vec3> sum(m.vertex_count(), glm::vec3(0));
    for (const glm::uvec3& t : m.indices) {
        const glm::vec3 n =
            glm::cross(m.current[t.y] - m.current[t.x], m.current[t.z] - m.current[t.x]);
        for (int k = 0; k < 3; ++k) sum[t[k]] += n;
    }
    for (glm::vec3& n : sum) n = glm::length(n) > 0 ? glm::normalize(n) : glm::vec3(0, 1, 0);
    return sum;
}

}  // namespace

TEST_CASE("a mesh-sequence frame with the same faces but another vertex count rebuilds",
          "[topology][scene]") {
    struct Variant {
        const char* name;
        uint32_t before, after;  // unreferenced vertices on frames 0-1 and on frames 2-3
    };
    for (const Variant& v : {Variant{"a vertex more", 0, 1}, Variant{"a vertex fewer", 1, 0},
                             Variant{"three vertices more", 1, 4}})
        for (const char* policy_text : {"refit", "every:100", "volume:1000"}) {
            INFO(v.name << ", policy " << policy_text);
            Scene s = sequence_scene([v](int f) { return sheet(f, f < 2 ? v.before : v.after); });
            const RebuildPolicy policy = RebuildPolicy::parse(policy_text);
            const MeshObject& obj = s.meshes[0];
            for (int f = 0; f < 4; ++f) {
                INFO("frame " << f);
                const TreeFrameStats st = update_scene(s, f, float(f) / 24.f, policy, {});
                CHECK(st.topology_changes == (f == 2 ? 1u : 0u));
                CHECK(st.rebuilds == (f == 0 ? 2u : f == 2 ? 1u : 0u));
                CHECK(obj.tree.built_frame() == (f < 2 ? 0 : 2));
                const TriangleMesh want = sheet(f, f < 2 ? v.before : v.after);
                REQUIRE(obj.mesh.vertex_count() == want.vertex_count());
                CHECK(obj.mesh.current.size() == want.vertex_count());
                CHECK(drtest::max_error(obj.mesh.current, want.rest) == 0.f);
                // Normals and the faces around each vertex follow the new vertex count.
                REQUIRE(obj.normals.size() == want.vertex_count());
                CHECK(obj.vertex_faces.start.size() == want.vertex_count() + 1);
                CHECK(drtest::max_error(obj.normals, expected_normals(want)) < 1e-6f);
                CHECK(validate(obj.tree.bvh(), triangle_boxes(obj.mesh)).empty());
            }
        }
}
