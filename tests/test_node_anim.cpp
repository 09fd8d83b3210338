// Node animation from files: a glTF scene's animated nodes move its meshes as instances of
// TransformNodes, checked against world positions computed by hand from the keys the test wrote.
#include <catch2/catch.hpp>
#include <glm/gtc/matrix_transform.hpp>

#include "gltf_writer.h"
#include "io/sequence.h"
#include "test_support.h"

using namespace dr;

namespace {

// One triangle used by two nodes: "mover" translates from the origin to (4, 0, 0) over 2 s;
// its child "spinner" sits at (0, 2, 0) in it and turns a quarter about z over the first second.
// `mover` is the mover's sampler interpolation; a cubic spline's tangents are all (1, 0, 0).
std::string write_two_nodes(const drtest::TempDir& dir, const std::string& mover = "LINEAR") {
    drtest::GltfWriter w;
    const int pos = w.floats({1, 0, 0, 0, 1, 0, 0, 0, 1}, 3);
    const int idx = w.indices({0, 1, 2});
    const int move_t = w.floats({0, 2}, 1);
    const int move_v = mover == "CUBICSPLINE"
                           ? w.floats({1, 0, 0, 0, 0, 0, 1, 0, 0, 1, 0, 0, 4, 0, 0, 1, 0, 0}, 3)
                           : w.floats({0, 0, 0, 4, 0, 0}, 3);
    const int spin_t = w.floats({0, 1}, 1);
    const float h = std::sqrt(0.5f);
    const int spin_v = w.floats({0, 0, 0, 1, 0, 0, h, h}, 4);
    const auto s = [](int i) { return std::to_string(i); };
    const std::string path = dir.file("two-nodes.gltf");
    w.write(path,
            "\"scene\":0,\"scenes\":[{\"nodes\":[0]}],"
            "\"nodes\":[{\"name\":\"mover\",\"mesh\":0,\"children\":[1]},"
            "{\"name\":\"spinner\",\"mesh\":0,\"translation\":[0,2,0]}],"
            "\"meshes\":[{\"name\":\"tri\",\"primitives\":[{\"attributes\":{\"POSITION\":" +
                s(pos) + "},\"indices\":" + s(idx) +
                "}]}],"
                "\"animations\":[{\"name\":\"go\",\"channels\":["
                "{\"sampler\":0,\"target\":{\"node\":0,\"path\":\"translation\"}},"
                "{\"sampler\":1,\"target\":{\"node\":1,\"path\":\"rotation\"}}],"
                "\"samplers\":[{\"input\":" +
                s(move_t) + ",\"output\":" + s(move_v) + ",\"interpolation\":\"" + mover +
                "\"},{\"input\":" + s(spin_t) + ",\"output\":" + s(spin_v) + "}]}]");
    return path;
}

std::string sequence_text(const std::string& extra) {
    return "frames = { count = 10, fps = 10 }\n"
           "camera = { from = [0, 0, 10], at = [0, 0, 0] }\n"
           "[[meshes]]\nname = \"rig\"\nfile = \"two-nodes.gltf\"\nscene = true\n" +
           extra;
}

// World corners of every instance's triangle at t.
std::vector<std::vector<glm::vec3>> world_triangles(const Scene& scene, float t) {
    const std::vector<glm::mat4> worlds = node_worlds(scene.nodes, t);
    std::vector<std::vector<glm::vec3>> out;
    for (const Instance& inst : scene.instances) {
        REQUIRE(inst.node >= 0);
        const TriangleMesh& m = scene.meshes[inst.mesh].mesh;
        REQUIRE(m.indices.size() == 1);
        std::vector<glm::vec3> corners;
        for (int c = 0; c < 3; ++c)
            corners.push_back(
                glm::vec3(worlds[size_t(inst.node)] * glm::vec4(m.rest[m.indices[0][c]], 1.f)));
        out.push_back(corners);
    }
    return out;
}

// The hand-computed corners: the mover's triangle translated by 2t (held after 2 s), the
// spinner's turned by a quarter turn times min(t, 1) about z, then lifted by 2, then moved
// with the mover.
std::vector<glm::vec3> expected(bool spinner, float t) {
    const std::vector<glm::vec3> tri{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    const glm::vec3 move(2.f * std::min(t, 2.f), 0, 0);
    const float a = glm::half_pi<float>() * std::min(t, 1.f);
    std::vector<glm::vec3> out;
    for (const glm::vec3& p : tri) {
        if (!spinner) {
            out.push_back(move + p);
            continue;
        }
        const glm::vec3 turned(std::cos(a) * p.x - std::sin(a) * p.y,
                               std::sin(a) * p.x + std::cos(a) * p.y, p.z);
        out.push_back(move + glm::vec3(0, 2, 0) + turned);
    }
    return out;
}

bool near(const std::vector<glm::vec3>& a, const std::vector<glm::vec3>& b) {
    for (size_t i = 0; i < a.size(); ++i)
        if (glm::length(a[i] - b[i]) > 1e-5f) return false;
    return true;
}

}  // namespace

TEST_CASE("a glTF scene's node keys move its meshes as instances", "[node_anim]") {
    drtest::TempDir dir;
    write_two_nodes(dir);
    const Sequence seq = load_sequence(dir.write("s.toml", sequence_text("loop = false\n")));
    REQUIRE(seq.scene.meshes.size() == 1);
    REQUIRE(seq.scene.meshes[0].name == "rig/tri");
    REQUIRE(seq.scene.instances.size() == 2);
    // Which instance is which, from the rest pose.
    const auto rest = world_triangles(seq.scene, 0.f);
    std::vector<bool> spinner;
    for (const auto& tri : rest) {
        const bool s = near(tri, expected(true, 0.f));
        REQUIRE((s || near(tri, expected(false, 0.f))));
        spinner.push_back(s);
    }
    REQUIRE(spinner[0] != spinner[1]);
    for (float t : {0.f, 0.25f, 0.5f, 1.f, 1.3f, 2.f, 3.5f}) {
        INFO("t = " << t);
        const auto got = world_triangles(seq.scene, t);
        for (size_t i = 0; i < got.size(); ++i) {
            const auto want = expected(spinner[i], t);
            for (int c = 0; c < 3; ++c) {
                INFO("instance " << i << " corner " << c);
                CHECK(glm::length(got[i][size_t(c)] - want[size_t(c)]) <= 1e-5f);
            }
        }
    }
}

// The mover's x at t under its sampler: STEP holds 0 until 2 s; CUBICSPLINE is the Hermite from
// 0 to 4 over 2 s with tangents of 1 per second, held after.
float mover_x(const std::string& interpolation, float t) {
    if (interpolation == "STEP") return t < 2.f ? 0.f : 4.f;
    const float s = std::min(t, 2.f) / 2.f, dt = 2.f;
    return (s * s * s - 2 * s * s + s) * dt + (-2 * s * s * s + 3 * s * s) * 4.f +
           (s * s * s - s * s) * dt;
}

TEST_CASE("a glTF scene's step and cubic-spline node keys play as the file says", "[node_anim]") {
    for (const std::string mode : {"STEP", "CUBICSPLINE"}) {
        INFO(mode);
        drtest::TempDir dir;
        write_two_nodes(dir, mode);
        const Sequence seq = load_sequence(dir.write("s.toml", sequence_text("loop = false\n")));
        const std::vector<glm::mat4> rest = node_worlds(seq.scene.nodes, 0.f);
        for (float t : {0.f, 0.5f, 1.f, 1.5f, 1.99f, 2.f, 3.f}) {
            INFO("t = " << t);
            const std::vector<glm::mat4> w = node_worlds(seq.scene.nodes, t);
            // Every instance moves with the mover: its origin's x shift is the mover's.
            for (const Instance& inst : seq.scene.instances) {
                const float dx = w[size_t(inst.node)][3].x - rest[size_t(inst.node)][3].x;
                CHECK(dx == Approx(mover_x(mode, t)).margin(1e-5));
            }
        }
    }
}

TEST_CASE("a looping scene clip starts again after its duration", "[node_anim]") {
    drtest::TempDir dir;
    write_two_nodes(dir);
    const Sequence seq = load_sequence(dir.write("s.toml", sequence_text("")));
    for (float t : {0.3f, 1.5f}) {
        const auto a = world_triangles(seq.scene, t), b = world_triangles(seq.scene, t + 2.f);
        for (size_t i = 0; i < a.size(); ++i) CHECK(near(a[i], b[i]));
    }
}

TEST_CASE("a scene's size fits its first frame", "[node_anim]") {
    drtest::TempDir dir;
    write_two_nodes(dir);
    const Sequence seq = load_sequence(dir.write("s.toml", sequence_text("size = 2\n")));
    Aabb box;
    for (const auto& tri : world_triangles(seq.scene, 0.f))
        for (const glm::vec3& p : tri) box.grow(p);
    const glm::vec3 e = box.extent();
    CHECK(std::max({e.x, e.y, e.z}) == Approx(2.f));
    CHECK(glm::length(box.center()) < 1e-5f);
}

TEST_CASE("a scene of instances refuses keys it cannot use", "[node_anim]") {
    drtest::TempDir dir;
    write_two_nodes(dir);
    for (const char* extra :
         {"deform = [{ type = \"twist\" }]\n", "clip = \"run\"\n", "clip = 3\n", "colour = 1\n"}) {
        INFO(extra);
        try {
            (void)load_sequence(dir.write("s.toml", sequence_text(extra)));
            FAIL("accepted");
        } catch (const InputError& e) {
            const std::string what = e.what();
            CHECK(what.find("meshes") != std::string::npos);
            CHECK(what.find('\n') == std::string::npos);
        }
    }
}
