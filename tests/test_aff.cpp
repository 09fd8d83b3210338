// AFF (BART's scene format): every command read from small files the tests write, the values
// checked against what the file says; malformed files are InputErrors naming file:line; tpa
// triangles, keyframed transforms, includes and nested blocks against values worked by hand.
#include <catch2/catch.hpp>
#include <cmath>
#include <glm/gtc/matrix_transform.hpp>
#include <string>

#include "io/aff_reader.h"
#include "io/aff_scene.h"
#include "io/sequence.h"
#include "render_support.h"
#include "test_support.h"

using namespace dr;

namespace {

bool near(const glm::vec3& a, const glm::vec3& b, float eps = 1e-5f) {
    return glm::all(glm::lessThanEqual(glm::abs(a - b), glm::vec3(eps)));
}

glm::vec3 apply(const glm::mat4& m, const glm::vec3& p) {
    return glm::vec3(m * glm::vec4(p, 1));
}

const char* kView = "v\nfrom 0 0 5\nat 0 0 0\nup 0 1 0\nangle 40\nhither 0.1\nresolution 64 48\n";

// The message of the InputError that reading `path` throws, or "" when it reads.
std::string error_of(const std::string& path) {
    try {
        aff::read_aff(path);
    } catch (const InputError& e) {
        return e.what();
    }
    return "";
}

}  // namespace

TEST_CASE("aff: every command is read with the values the file gives", "[aff]") {
    drtest::TempDir dir;
    dir.write("part.aff", "# an included part\np 3\n0 0 0\n1 0 0\n0 1 0\n");
    const std::string path = dir.write(
        "scene.aff", std::string(kView) +
                         "b 0.1 0.2 0.3   % background\n"
                         "am 0.5 0.5 0.5\n"
                         "a 1 3 9\n"
                         "l 1 2 3\n"
                         "l 4 5 6 0.25 0.5 0.75\n"
                         "f 1 0.5 0.25 0.8 0.2 10 0 1\n"
                         "p 4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
                         "pp 3\n0 0 1 0 0 1\n1 0 1 0 0 1\n0 1 1 0 0 1\n"
                         "tt wood\n0 0 2 0 0\n1 0 2 1 0\n0 1 2 0 1\n"
                         "fm 0.1 0.1 0.1  0.2 0.4 0.6  0.3 0.3 0.3  20 0 1\n"
                         "m\nvertices 4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
                         "normals 1\n0 0 1\n"
                         "texturecoords 1 tex.ppm\n0 0\n"
                         "triangles 2\n0 1 2 0 0 0 0 0 0\n0 2 3 0 0 0 0 0 0\n"
                         "c 0 0 0 1 0 1 0 1\nc 0 0 0 1 0 1 0 1\ns 0 0 0 1\n"
                         "xs 2 2 2\n0 0 1 90\n1 2 3\n{\n  i 0 part.aff\n}\n"
                         "x spin\n{\n  tpa 2\n  0\n  0 0 0 0 0 1\n  1 0 0 0 0 1\n  0 1 0 0 0 1\n"
                         "  2\n  2 0 0 0 0 1\n  3 0 0 0 0 1\n  2 1 0 0 0 1\n}\n"
                         "k spin\n{\n  transl 4\n  0 0 0 0 0 0 0\n  1 1 0 0 0.5 0 0\n"
                         "  2 2 0 0 0 0.5 0\n  3 3 0 0 0 0 0.5\n"
                         "  rot 4\n  0 0 1 0 0 0 0 0\n  1 0 1 0 45 0 0 0\n  2 0 1 0 90 0 0 0\n"
                         "  3 0 1 0 135 0 0 0\n"
                         "  scale 4\n  0 1 1 1 0 0 0\n  1 1 1 1 0 0 0\n  2 2 2 2 0 0 0\n"
                         "  3 2 2 2 0 0 0\n}\n");
    const aff::File f = aff::read_aff(path);

    CHECK(f.view.given);
    CHECK(f.view.from == glm::vec3(0, 0, 5));
    CHECK(f.view.angle == 40.f);
    CHECK(f.view.hither == 0.1f);
    CHECK(f.view.width == 64);
    CHECK(f.view.height == 48);
    CHECK(f.background == glm::vec3(0.1f, 0.2f, 0.3f));
    CHECK(f.ambient == glm::vec3(0.5f));
    CHECK(f.span.given);
    CHECK(f.span.start == 1.f);
    CHECK(f.span.end == 3.f);
    CHECK(f.span.frames == 9);
    REQUIRE(f.lights.size() == 2);
    CHECK(f.lights[0].position == glm::vec3(1, 2, 3));
    CHECK(f.lights[0].color == glm::vec3(1));
    CHECK(f.lights[1].color == glm::vec3(0.25f, 0.5f, 0.75f));

    // p, pp and tt under one node and material are one run: 2 + 1 + 1 fan triangles.
    REQUIRE(f.meshes.size() == 3);
    const aff::Mesh& run = f.meshes[0];
    CHECK(run.node == -1);
    CHECK(run.positions.size() == 10);
    REQUIRE(run.triangles.size() == 4);
    CHECK(run.triangles[0] == glm::uvec3(0, 1, 2));
    CHECK(run.triangles[1] == glm::uvec3(0, 2, 3));
    CHECK(run.triangles[3] == glm::uvec3(7, 8, 9));
    CHECK(run.positions[9] == glm::vec3(0, 1, 2));
    CHECK(near(run.material.diffuse, glm::vec3(0.8f, 0.4f, 0.2f)));
    CHECK(!run.smooth);

    const aff::Mesh& m = f.meshes[1];
    CHECK(m.material.diffuse == glm::vec3(0.2f, 0.4f, 0.6f));
    CHECK(m.material.ambient == glm::vec3(0.1f));
    CHECK(m.positions.size() == 4);
    REQUIRE(m.triangles.size() == 2);
    CHECK(m.triangles[1] == glm::uvec3(0, 2, 3));
    CHECK(m.smooth);

    REQUIRE(f.nodes.size() == 2);
    CHECK(!f.nodes[0].animated());
    CHECK(f.nodes[0].scale == glm::vec3(2));
    CHECK(f.nodes[0].axis == glm::vec3(0, 0, 1));
    CHECK(f.nodes[0].degrees == 90.f);
    CHECK(f.nodes[0].translate == glm::vec3(1, 2, 3));
    CHECK(f.nodes[1].name == "spin");
    CHECK(f.nodes[1].parent == -1);
    CHECK(f.meshes[2].node == 0);  // the included polygon sits in the xs block

    REQUIRE(f.animated_meshes.size() == 1);
    const aff::AnimatedMesh& am = f.animated_meshes[0];
    CHECK(am.node == 1);
    REQUIRE(am.triangles.size() == 1);
    CHECK(am.triangles[0].times == std::vector<float>{0, 2});
    CHECK(am.triangles[0].corners[1][2] == glm::vec3(2, 1, 0));

    REQUIRE(f.keys.size() == 1);
    const aff::KeyBlock& k = f.keys[0];
    CHECK(k.name == "spin");
    REQUIRE(k.transl.size() == 4);
    CHECK(k.transl[1].time == 1.f);
    CHECK(k.transl[1].value == glm::vec3(1, 0, 0));
    CHECK(k.transl[1].tension == 0.5f);
    CHECK(k.transl[2].continuity == 0.5f);
    CHECK(k.transl[3].bias == 0.5f);
    REQUIRE(k.rot.size() == 4);
    CHECK(k.rot[2].value == glm::vec3(0, 1, 0));
    CHECK(k.rot[2].degrees == 90.f);
    REQUIRE(k.scale.size() == 4);
    CHECK(k.scale[2].value == glm::vec3(2));

    // One warning per kind: two cones, one sphere, textures on a tt and on a mesh.
    int cones = 0;
    for (const std::string& w : f.warnings) cones += w.find("cones") != std::string::npos;
    CHECK(cones == 1);
    CHECK(f.warnings.size() == 4);
}

TEST_CASE("aff: malformed files are InputErrors naming file:line", "[aff]") {
    drtest::TempDir dir;
    struct Case {
        const char* text;
        int line;
        const char* says;
    };
    const Case cases[] = {
        {"b 0 0 0\nq 1 2 3\n", 2, "unknown command 'q'"},
        {"p 2\n0 0 0\n1 0 0\n", 1, "vertex count 2 is out of range"},
        {"p 3\n0 0 0\n1 0 0\n", 1, "the file ends after 2"},
        {"p 3\n0 0 0\n1 x 0\n0 1 0\n", 3, "expected a number"},
        {"m\nvertices 3\n0 0 0\n1 0 0\n0 1 0\ntriangles 1\n0 1 3\n", 7, "vertex index 3"},
        {"m\nvertices 1\n0 0 0\n", 3, "a mesh's triangles"},
        {"x a\n{\nk a\n{\ntransl 4\n0 0 0 0 0 0 0\n1 0 0 0 0 0 0\n", 5, "file ends after 2"},
        {"x a\n{\n}\nk a\n{\nrot 3\n0 0 1 0 0 0 0 0\n1 0 1 0 0 0 0 0\n2 0 1 0 0 0 0 0\n}\n", 6,
         "out of range (4"},
        {"x a\n{\n}\nk a\n{\nspin 4\n}\n", 6, "unknown keyframe channel 'spin'"},
        {"x a\n{\n}\nk a\n{\n", 5, "file ends"},
        {"xs 1 1 1\n0 0 1 0\n0 0 0\n{\np 3\n0 0 0\n1 0 0\n0 1 0\n", 1, "never closed"},
        {"b 0 0 0\n}\n", 2, "'}' closes no block"},
        {"{\n", 1, "opens no block"},
        {"i 0 missing.aff\n", 1, "no such file"},
        {"tpa 2\n0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n", 1, "the file ends after 1"},
        {"tpa 1\n0\n0 0 0 0 0 1\n1e39 0 0 0 0 1\n0 1 0 0 0 1\n", 4, "number"},
        {"a 2 1 10\n", 1, "end time must be after"},
        {"x a\n{\n}\nk a\n{\n}\nk a\n{\n}\n", 7, "a second 'k a'"},
        {"xs 1 1 1\n0 0 0 30\n0 0 0\n{\n}\n", 3, "zero axis"},
    };
    for (const Case& c : cases) {
        const std::string path = dir.write("bad.aff", c.text);
        const std::string e = error_of(path);
        INFO(c.text);
        INFO(e);
        CHECK(e.find(path + ":" + std::to_string(c.line) + ":") == 0);
        CHECK(e.find(c.says) != std::string::npos);
    }
}

TEST_CASE("aff: include cycles and blocks closed in another file are errors", "[aff]") {
    drtest::TempDir dir;
    dir.write("a.aff", "b 0 0 0\ni 0 b.aff\n");
    dir.write("b.aff", "\ni 0 a.aff\n");
    const std::string e = error_of(dir.file("a.aff"));
    CHECK(e.find(dir.file("b.aff") + ":2:") == 0);
    CHECK(e.find("include cycle") != std::string::npos);

    dir.write("open.aff", "xs 1 1 1\n0 0 1 0\n0 0 0\n{\ni 0 close.aff\n");
    dir.write("close.aff", "}\n");
    CHECK(error_of(dir.file("open.aff")).find(dir.file("close.aff") + ":1:") == 0);
}

TEST_CASE("aff: what real files do is read, with a warning", "[aff]") {
    drtest::TempDir dir;
    // A file included twice brings its keyframes twice; keys that go back in time are skipped;
    // keyframes for no transform are ignored.
    dir.write("wheel.aff",
              "x wheel\n{\n}\nk wheel\n{\ntransl 4\n0 0 0 0 0 0 0\n1 1 0 0 0 0 0\n"
              "2 2 0 0 0 0 0\n3 3 0 0 0 0 0\n}\n");
    const std::string path =
        dir.write("car.aff",
                  "i 0 wheel.aff\ni 0 wheel.aff\n"
                  "k old_camera\n{\ntransl 6\n0 0 0 0 0 0 0\n1 1 0 0 0 0 0\n0.5 9 9 9 0 0 0\n"
                  "2 2 0 0 0 0 0\n3 3 0 0 0 0 0\n4 4 0 0 0 0 0\n}\n");
    const aff::File f = aff::read_aff(path);
    REQUIRE(f.keys.size() == 2);
    CHECK(f.nodes.size() == 2);
    REQUIRE(f.keys[1].transl.size() == 5);
    CHECK(f.keys[1].transl[2].time == 2.f);
    CHECK(f.warnings.size() == 2);
}

TEST_CASE("aff: tpa triangles move linearly between their keys", "[aff]") {
    drtest::TempDir dir;
    // Keys at file times 1, 3, 3 (a jump) and 5; the animation starts at 1, so scene time 0 is
    // file time 1.
    const std::string path = dir.write("tpa.aff", std::string(kView) +
                                                      "a 1 5 5\n"
                                                      "tpa 4\n"
                                                      "1\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n"
                                                      "3\n2 0 0 0 0 1\n3 0 0 0 0 1\n2 1 0 0 0 1\n"
                                                      "3\n2 4 0 0 0 1\n3 4 0 0 0 1\n2 5 0 0 0 1\n"
                                                      "5\n2 4 8 0 0 1\n3 4 8 0 0 1\n2 5 8 0 0 1\n");
    Sequence seq = load_sequence(path);
    CHECK(seq.settings.frame_count == 5);
    CHECK(seq.settings.fps == Approx(1.0));
    REQUIRE(seq.scene.meshes.size() == 1);
    MeshObject& obj = seq.scene.meshes[0];
    REQUIRE(obj.mesh.vertex_count() == 3);
    const auto pose = [&](float t) {
        std::vector<glm::vec3> out(3);
        anim::deform(obj.mesh.rest, obj.rest_info, obj.deformers, t, out);
        return out;
    };
    // Before the first key: the first key. Scene time 0.5 is a quarter of the way from file
    // time 1 to 3: x moves by 2 * 0.25.
    CHECK(near(pose(-1.f)[1], glm::vec3(1, 0, 0)));
    CHECK(near(pose(0.5f)[0], glm::vec3(0.5f, 0, 0)));
    CHECK(near(pose(0.5f)[2], glm::vec3(0.5f, 1, 0)));
    CHECK(near(pose(1.5f)[1], glm::vec3(2.5f, 0, 0)));
    // At the jump the later key holds; then the last segment, then the last key.
    CHECK(near(pose(2.f)[0], glm::vec3(2, 4, 0)));
    CHECK(near(pose(3.f)[2], glm::vec3(2, 5, 4)));
    CHECK(near(pose(9.f)[1], glm::vec3(3, 4, 8)));
}

TEST_CASE("aff: an x transform follows its keys, held outside keys 1 .. n-2", "[aff]") {
    drtest::TempDir dir;
    const std::string path = dir.write(
        "x.aff", std::string(kView) +
                     "a 0 4 5\n"
                     "x arm\n{\np 3\n0 0 0\n1 0 0\n0 1 0\n}\n"
                     "k arm\n{\n"
                     "transl 5\n-1 9 9 9 0 0 0\n0 1 0 0 0 0 0\n1 2 1 0 0.3 0 0\n"
                     "3 4 1 2 0 0.2 0.1\n5 9 9 9 0 0 0\n"
                     "rot 4\n0 0 1 0 0 0 0 0\n1 0 1 0 30 0 0 0\n2 1 0 0 90 0 0 0\n"
                     "3 0 0 1 0 0 0 0\n"
                     "scale 4\n0 1 1 1 0 0 0\n1 2 2 2 0 0 0\n3 1 3 1 0 0 0\n4 1 1 1 0 0 0\n"
                     "}\n");
    Sequence seq = load_sequence(path);
    REQUIRE(seq.scene.nodes.size() == 1);
    REQUIRE(seq.scene.nodes[0].motion);
    const anim::TransformMotion& motion = *seq.scene.nodes[0].motion;
    CHECK(seq.scene.instances[0].node == 0);
    // The translation at its key 1 (t = 0) and key 3 (t = 3, its n-2), the rotation and the
    // scale at their keys; each part written out by hand, applied to a point.
    const auto expect = [](glm::vec3 tr, glm::vec3 axis, float deg, glm::vec3 sc) {
        glm::mat4 m = glm::translate(glm::mat4(1), tr);
        m = glm::rotate(m, glm::radians(deg), glm::normalize(axis));
        return glm::scale(m, sc);
    };
    const glm::vec3 p(0.3f, -0.7f, 1.1f);
    // t = 1: translation key (2, 1, 0), rotation key 1 (30 about y), scale key 1 (2).
    CHECK(near(apply(motion.at(1.f), p), apply(expect({2, 1, 0}, {0, 1, 0}, 30, glm::vec3(2)), p)));
    // t = 2: rotation key 2 is its n-2; translation and scale between keys, so only check the
    // rotation part through a motion-free comparison of directions.
    const glm::mat3 r2 = glm::mat3(motion.at(2.f));
    const glm::vec3 d = glm::normalize(r2 * glm::vec3(0, 1, 0));
    CHECK(near(d, glm::vec3(0, 0, 1), 1e-4f));
    // Before key 1 every part holds its key 1; after key n-2 its key n-2.
    CHECK(
        near(apply(motion.at(-3.f), p), apply(expect({1, 0, 0}, {0, 1, 0}, 30, glm::vec3(2)), p)));
    CHECK(near(apply(motion.at(3.5f), p),
               apply(expect({4, 1, 2}, {1, 0, 0}, 90, glm::vec3(1, 3, 1)), p), 1e-4f));
}

TEST_CASE("aff: includes and nested xs blocks compose as hand-multiplied matrices", "[aff]") {
    drtest::TempDir dir;
    std::filesystem::create_directories(dir.path() / "parts");
    dir.write("parts/inner.aff",
              "xs 1 1 1\n0 0 1 90\n0 0 0\n{\n"
              "  xs 1 1 1\n  1 0 0 0\n  0 0 1\n  {\n    p 3\n1 0 0\n0 1 0\n0 0 0\n  }\n}\n");
    const std::string path =
        dir.write("outer.aff",
                  std::string(kView) + "xs 2 2 2\n0 1 0 0\n10 0 0\n{\n  i 0 parts/inner.aff\n}\n");
    Sequence seq = load_sequence(path);
    REQUIRE(seq.scene.instances.size() == 1);
    const Instance& inst = seq.scene.instances[0];
    CHECK(inst.node == -1);  // static blocks only: placed once, never posed
    const std::vector<glm::vec3>& rest = seq.scene.meshes[inst.mesh].mesh.rest;
    // (1,0,0): inner translate -> (1,0,1); 90 degrees about z -> (0,1,1); scale 2 -> (0,2,2);
    // translate (10,0,0) -> (10,2,2). (0,1,0) -> (0,1,1) -> (-1,0,1) -> (-2,0,2) -> (8,0,2).
    CHECK(near(apply(inst.to_world, rest[0]), glm::vec3(10, 2, 2)));
    CHECK(near(apply(inst.to_world, rest[1]), glm::vec3(8, 0, 2)));
    CHECK(near(apply(inst.to_world, rest[2]), glm::vec3(10, 0, 2)));
}

TEST_CASE("aff: k camera places the viewer and turns its -z view", "[aff]") {
    drtest::TempDir dir;
    const std::string path = dir.write(
        "cam.aff", std::string(kView) +
                       "a 0 2 3\np 3\n0 0 0\n1 0 0\n0 1 0\n"
                       "k camera\n{\n"
                       "transl 4\n0 0 0 0 0 0 0\n0 1 2 3 0 0 0\n2 1 2 3 0 0 0\n3 1 2 3 0 0 0\n"
                       "rot 4\n0 0 1 0 90 0 0 0\n0 0 1 0 90 0 0 0\n2 0 1 0 90 0 0 0\n"
                       "3 0 1 0 90 0 0 0\n}\n");
    Sequence seq = load_sequence(path);
    pose_scene(seq.scene, 1.f);
    const CameraSpec& c = seq.scene.camera;
    CHECK(near(c.from, glm::vec3(1, 2, 3)));
    // 90 degrees about y turns -z into -x; y stays up.
    CHECK(near(glm::normalize(c.at - c.from), glm::vec3(-1, 0, 0)));
    CHECK(near(glm::normalize(c.up), glm::vec3(0, 1, 0)));
    CHECK(c.fov_degrees == 40.f);
}

TEST_CASE("aff: a sequence file naming an AFF scene sets frames and output", "[aff]") {
    drtest::TempDir dir;
    dir.write("s.aff", std::string(kView) + "a 0 10 11\nl 0 5 0\np 3\n0 0 0\n1 0 0\n0 1 0\n");
    const std::string seq_path = dir.write(
        "s.toml", "scene = \"s.aff\"\n[frames]\ncount = 4\n[output]\npattern = \"f.####.png\"\n");
    Sequence seq = load_sequence(seq_path);
    CHECK(seq.settings.frame_count == 4);
    CHECK(seq.settings.fps == Approx(1.0));  // (11 - 1) / (10 - 0), from the AFF file
    CHECK(seq.settings.width == 64);
    CHECK(seq.settings.height == 48);
    REQUIRE(seq.scene.lights.size() == 1);
    CHECK(seq.scene.lights[0].type == Light::Type::point);
    CHECK(seq.scene.lights[0].position == glm::vec3(0, 5, 0));

    dir.write("bad.toml", "scene = \"s.aff\"\n[camera]\nfov = 30\n");
    CHECK_THROWS_AS(load_sequence(dir.file("bad.toml")), InputError);
    dir.write("none.toml", "scene = \"nowhere.aff\"\n");
    CHECK_THROWS_AS(load_sequence(dir.file("none.toml")), InputError);
}

TEST_CASE("aff: deformray render takes an AFF file", "[aff]") {
    drtest::TempDir dir;
    dir.write("tiny.aff", std::string(kView) +
                              "a 0 1 2\nl 0 0 4\nc 0 0 0 1 0 1 0 1\nc 0 0 0 1 0 1 0 1\n"
                              "x move\n{\np 3\n-1 -1 0\n1 -1 0\n0 1 0\n}\n"
                              "k move\n{\ntransl 4\n0 0 0 0 0 0 0\n0 0 0 0 0 0 0\n"
                              "1 1 0 0 0 0 0\n1 1 0 0 0 0 0\n}\n");
    const drtest::CliResult ok = drtest::run_deformray(dir, "render tiny.aff -q", dir.path());
    INFO(ok.err);
    CHECK(ok.code == 0);
    CHECK(drtest::count_lines(ok.err) == 1);  // one warning for the two cones
    const drtest::Pixels first = drtest::read_pixels(dir.file("out/frame.0000.png"));
    const drtest::Pixels last = drtest::read_pixels(dir.file("out/frame.0001.png"));
    REQUIRE(first.ok);
    REQUIRE(last.ok);
    CHECK(first.width == 64);
    CHECK(first.height == 48);
    CHECK(!drtest::same_pixels(first, last));  // the triangle moved

    dir.write("bad.aff", "b 0 0 0\nfrobnicate\n");
    const drtest::CliResult bad = drtest::run_deformray(dir, "render bad.aff", dir.path());
    CHECK(bad.code == 2);
    CHECK(drtest::count_lines(bad.err) == 1);
    CHECK(bad.err.find("bad.aff:2: unknown command 'frobnicate'") != std::string::npos);
}

TEST_CASE("aff: keyframed translation between keys is BART's Kochanek-Bartels cubic", "[aff]") {
    // Unevenly spaced keys with tension, continuity and bias; the oracle is the cubic BART's
    // spline builds per segment, written out here: Hermite in u = (t - t1) / (t2 - t1) from key
    // 1 to key 2, with tangents from the neighbouring keys scaled for the uneven spacing.
    struct Key {
        float t;
        glm::vec3 p;
        float tension, continuity, bias;
    };
    const Key k[5] = {{-1, {0, 0, 0}, 0, 0, 0},
                      {0, {1, 0, 2}, 0.2f, -0.3f, 0.1f},
                      {1.5f, {2, 3, 1}, -0.1f, 0.4f, -0.2f},
                      {2, {0, 1, -1}, 0.3f, 0.1f, 0.5f},
                      {4, {5, 5, 5}, 0, 0, 0}};
    std::string text = std::string(kView) + "a 0 2 3\nx m\n{\np 3\n0 0 0\n1 0 0\n0 1 0\n}\n" +
                       "k m\n{\ntransl 5\n";
    for (const Key& key : k)
        text += std::to_string(key.t) + " " + std::to_string(key.p.x) + " " +
                std::to_string(key.p.y) + " " + std::to_string(key.p.z) + " " +
                std::to_string(key.tension) + " " + std::to_string(key.continuity) + " " +
                std::to_string(key.bias) + "\n";
    text += "}\n";
    drtest::TempDir dir;
    Sequence seq = load_sequence(dir.write("kb.aff", text));
    const anim::TransformMotion& motion = *seq.scene.nodes[0].motion;
    const auto oracle = [&](int i, float t) {
        const Key &k0 = k[i - 1], &k1 = k[i], &k2 = k[i + 1], &k3 = k[i + 2];
        const glm::vec3 dp = k2.p - k1.p;
        const float adj0 = 2 * (k2.t - k1.t) / (k2.t - k0.t);
        const float adj1 = 2 * (k2.t - k1.t) / (k3.t - k1.t);
        const float a0 = 0.5f * adj0 * (1 - k1.tension), a1 = 0.5f * adj1 * (1 - k2.tension);
        const glm::vec3 out = a0 * (1 + k1.continuity) * (1 + k1.bias) * (k1.p - k0.p) +
                              a0 * (1 - k1.continuity) * (1 - k1.bias) * dp;
        const glm::vec3 in = a1 * (1 - k2.continuity) * (1 + k2.bias) * dp +
                             a1 * (1 + k2.continuity) * (1 - k2.bias) * (k3.p - k2.p);
        const float u = (t - k1.t) / (k2.t - k1.t), u2 = u * u, u3 = u2 * u;
        return (2 * u3 - 3 * u2 + 1) * k1.p + (u3 - 2 * u2 + u) * out + (-2 * u3 + 3 * u2) * k2.p +
               (u3 - u2) * in;
    };
    for (float t : {0.3f, 0.75f, 1.2f})
        CHECK(near(glm::vec3(motion.at(t)[3]), oracle(1, t), 1e-4f));
    for (float t : {1.6f, 1.9f}) CHECK(near(glm::vec3(motion.at(t)[3]), oracle(2, t), 1e-4f));
}
