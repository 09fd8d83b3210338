// Scene animation from sequence files: a camera keyed to stand still renders the bytes of a fixed
// one; an instance moved by keys renders the pixels of its mesh moved by the same transform; the
// top tree under moving instances keeps exact boxes (refit) and equals a fresh build (rebuild);
// nested groups, spins, orbits, frame-unit keys and keyed lights give the hand-composed values;
// malformed keyed forms are one-line errors naming file:line:column and the key; the shipped
// animated sequences load and render.
#include <catch2/catch.hpp>
#include <cctype>
#include <cstring>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/quaternion.hpp>
#include <numbers>
#include <string>
#include <vector>

#include "bvh/metrics.h"
#include "io/sequence.h"
#include "policy/policy.h"
#include "render/render.h"
#include "scene/frame_update.h"
#include "test_support.h"

using namespace dr;

namespace {

constexpr float kPi = std::numbers::pi_v<float>;

Image render_at(Sequence& seq, int frame, const std::string& policy = "refit") {
    update_scene(seq.scene, frame, seq.settings.time_of(frame), RebuildPolicy::parse(policy),
                 seq.settings.build);
    RenderCounters counters;
    return render_frame(seq.scene, {64, 48, 1, uint32_t(frame)}, counters);
}

std::string load_error(const std::string& path) {
    try {
        load_sequence(path);
    } catch (const InputError& e) {
        return e.what();
    }
    return "<no error>";
}

bool near(const glm::mat4& a, const glm::mat4& b, float tol = 1e-5f) {
    for (int c = 0; c < 4; ++c)
        for (int r = 0; r < 4; ++r)
            if (std::abs(a[c][r] - b[c][r]) > tol) return false;
    return true;
}

// Points are scaled, rotated about x, then y, then z, then translated: as sequence files say.
glm::mat4 trs(glm::vec3 t, glm::vec3 angles, glm::vec3 s) {
    glm::mat4 m = glm::translate(glm::mat4(1), t);
    m = glm::rotate(m, angles.z, glm::vec3(0, 0, 1));
    m = glm::rotate(m, angles.y, glm::vec3(0, 1, 0));
    m = glm::rotate(m, angles.x, glm::vec3(1, 0, 0));
    return glm::scale(m, s);
}

// A spin about `axis` through `center` by `angle`.
glm::mat4 spin(glm::vec3 axis, glm::vec3 center, float angle) {
    return glm::translate(glm::mat4(1), center) * glm::rotate(glm::mat4(1), angle, axis) *
           glm::translate(glm::mat4(1), -center);
}

const char* kLights =
    "[[lights]]\ntype = \"direct\"\ndirection = [-1, 2, 1]\n"
    "[[lights]]\ntype = \"point\"\nposition = [1.5, 3, 2]\nintensity = 8\n";

}  // namespace

TEST_CASE("a camera keyed to stand still renders the same bytes as a fixed camera",
          "[scene_motion]") {
    drtest::TempDir dir;
    const std::string scene = std::string(kLights) +
                              "[[meshes]]\nname = \"ball\"\nicosphere = { level = 2 }\n"
                              "deform = [{ type = \"wave\", amplitude = 0.1 }]\n"
                              "[[meshes]]\nname = \"ground\"\nbox = [4, 0.1, 4]\n"
                              "[[instances]]\nmesh = \"ground\"\ntranslate = [0, -1.2, 0]\n";
    const std::string fixed =
        dir.write("fixed.toml",
                  "frames = { count = 4 }\ncamera = { fov = 35, from = [0.3, 1.2, 4.5], "
                  "at = [0, 0.1, 0], up = [0, 1, 0.2] }\n" +
                      scene);
    const std::string keyed = dir.write(
        "keyed.toml",
        "frames = { count = 4 }\n[camera]\n"
        "fov = { keys = [[0, 35], [0.1, 35]], interpolation = \"step\" }\n"
        "from = { keys = [[0, [0.3, 1.2, 4.5]], [0.05, [0.3, 1.2, 4.5]], [0.2, [0.3, 1.2, 4.5]]], "
        "interpolation = \"kochanek_bartels\", tcb = [0.2, -0.3, 0.5] }\n"
        "at = { keys = [[0, [0, 0.1, 0]], [1, [0, 0.1, 0]], [2, [0, 0.1, 0]]], "
        "interpolation = \"catmull_rom\" }\n"
        "up = { keys = [[0, [0, 1, 0.2]], [3, [0, 1, 0.2]]], unit = \"frames\" }\n" +
            scene);
    Sequence a = load_sequence(fixed), b = load_sequence(keyed);
    CHECK(!a.scene.camera_motion.moves());
    CHECK(b.scene.camera_motion.moves());
    for (int frame : {0, 1, 3}) {
        INFO("frame " << frame);
        const Image ia = render_at(a, frame), ib = render_at(b, frame);
        CHECK(ia.rgb == ib.rgb);
    }
}

TEST_CASE("an instance moved by keys renders the pixels of its mesh moved by the same transform",
          "[scene_motion]") {
    // Integer translations of a box with vertices at halves and a camera at dyadic coordinates:
    // every coordinate the two scenes compute is then exact in float, so the hits are equal.
    drtest::TempDir dir;
    const std::string head =
        "frames = { count = 3, fps = 1 }\n"
        "camera = { from = [0.5, 2, 6], at = [0, 0, 0] }\n" +
        std::string(kLights) +
        "[[meshes]]\nname = \"ground\"\nbox = [8, 0.5, 8]\n"
        "[[instances]]\nmesh = \"ground\"\ntranslate = [0, -1, 0]\n"
        "[[meshes]]\nname = \"cube\"\nbox = [1, 1, 1]\n";
    const std::string moved =
        dir.write("moved.toml", head +
                                    "[[instances]]\nmesh = \"cube\"\n"
                                    "translate = { keys = [[0, [0, 0, 0]], [2, [2, 0, -2]]] }\n");
    const std::string still = dir.write("still.toml", head + "[[instances]]\nmesh = \"cube\"\n");
    Sequence a = load_sequence(moved);
    REQUIRE(a.scene.instances.back().node >= 0);
    for (int frame : {0, 1, 2}) {
        INFO("frame " << frame);
        Sequence b = load_sequence(still);
        const glm::vec3 offset(float(frame), 0, -float(frame));
        for (MeshObject& obj : b.scene.meshes)
            if (obj.name == "cube") {
                for (glm::vec3& p : obj.mesh.rest) p += offset;
                obj.mesh.current = obj.mesh.rest;
            }
        const Image ia = render_at(a, frame), ib = render_at(b, frame);
        CHECK(a.scene.instances.back().to_world == glm::translate(glm::mat4(1), offset));
        CHECK(ia.rgb == ib.rgb);
    }
}

TEST_CASE("the top tree under moving instances: exact refit boxes, rebuilds equal fresh builds",
          "[scene_motion]") {
    drtest::TempDir dir;
    std::string text =
        "frames = { count = 8, fps = 4 }\n"
        "[[meshes]]\nname = \"ball\"\nicosphere = { level = 1 }\n"
        "deform = [{ type = \"pulse\", amount = 0.3 }]\n"
        "[[meshes]]\nname = \"ring\"\ntorus = { nu = 12, nv = 6 }\n"
        "[[groups]]\nname = \"turntable\"\nspin = { axis = [0, 1, 0], rate = 1.3 }\n";
    for (int i = 0; i < 7; ++i) {
        const std::string x = std::to_string(i - 3);
        text += "[[instances]]\nmesh = \"" + std::string(i % 2 ? "ball" : "ring") + "\"\n";
        if (i % 3 == 0) text += "parent = \"turntable\"\ntranslate = [" + x + ", 0, 1]\n";
        if (i % 3 == 1)
            text += "translate = { keys = [[0, [" + x + ", 0, 0]], [1, [0, " + x +
                    ", 2]], [2, [1, 1, 1]]], interpolation = \"catmull_rom\" }\n";
        if (i % 3 == 2) text += "translate = [" + x + ", 1, -1]\nspin = { axis = [1, 0, 1] }\n";
    }
    const std::string path = dir.write("top.toml", text);
    for (const char* policy : {"refit", "rebuild"}) {
        INFO("policy " << policy);
        Sequence seq = load_sequence(path);
        const RebuildPolicy p = RebuildPolicy::parse(policy);
        BuildOptions one_per_leaf = seq.settings.build;
        one_per_leaf.leaf_size = 1;
        Aabb last_root;
        for (int frame = 0; frame < seq.settings.frame_count; ++frame) {
            INFO("frame " << frame);
            const TreeFrameStats st =
                update_scene(seq.scene, frame, seq.settings.time_of(frame), p, seq.settings.build);
            std::vector<Aabb> boxes;
            for (uint32_t i = 0; i < seq.scene.instances.size(); ++i)
                boxes.push_back(instance_world_box(seq.scene, i));
            const Bvh& top = seq.scene.top.bvh();
            const Bvh fresh = build_bvh(boxes, one_per_leaf);
            CHECK(drtest::same_bits(top.bounds(), fresh.bounds()));
            CHECK(validate(top, boxes).empty());
            size_t inexact = 0;
            for (const Node& n : top.nodes) {
                if (!n.is_leaf()) continue;
                Aabb b;
                for (uint32_t k = 0; k < n.count; ++k) b.grow(boxes[top.prims[n.first + k]]);
                inexact += !drtest::same_bits(b, n.box());
            }
            CHECK(inexact == 0);
            if (std::string(policy) == "rebuild") CHECK(drtest::same_bits(top, fresh));
            // The top tree is one of the trees counted (with every mesh tree at the first
            // frame, the moving ones after), and it moves.
            const uint32_t mesh_trees = frame == 0 ? 2 : 1;
            CHECK(st.rebuilds + st.refits == mesh_trees + 1);
            if (frame > 0) CHECK(!drtest::same_bits(top.bounds(), last_root));
            last_root = top.bounds();
        }
    }
}

TEST_CASE("nested groups, spins and keyed parts compose as the hand-multiplied matrices",
          "[scene_motion]") {
    drtest::TempDir dir;
    // The child group is listed before its parent: groups may name parents listed later.
    const std::string path =
        dir.write("nest.toml",
                  "frames = { count = 10, fps = 10 }\n"
                  "[[meshes]]\nname = \"m\"\nbox = [1, 2, 3]\n"
                  "[[groups]]\nname = \"arm\"\nparent = \"base\"\n"
                  "rotate = { keys = [[0, [0, 0, 0]], [1, { axis = [0, 0, 1], angle = 1 }]] }\n"
                  "scale = 2\n"
                  "[[groups]]\nname = \"base\"\ntranslate = [1, 2, 3]\nrotate = { y = 0.5 }\n"
                  "spin = { axis = [0, 1, 0], rate = 0.7, center = [1, 0, 0] }\n"
                  "[[instances]]\nmesh = \"m\"\nparent = \"arm\"\ntranslate = [0, 1, 0]\n"
                  "[[instances]]\nmesh = \"m\"\n"
                  "translate = { keys = [[0, [0, 0, 0]], [10, [5, 0, 0]]], unit = \"frames\" }\n"
                  "rotate = { keys = [[0, [0, 0, 0]], [10, [0, 0.8, 0]]], unit = \"frames\" }\n");
    Sequence seq = load_sequence(path);
    REQUIRE(seq.scene.instances.size() == 2);
    for (int frame : {0, 3, 7}) {
        const float t = seq.settings.time_of(frame);
        pose_scene(seq.scene, t);
        const glm::mat4 base =
            trs({1, 2, 3}, {0, 0.5f, 0}, glm::vec3(1)) * spin({0, 1, 0}, {1, 0, 0}, 0.7f * t);
        const glm::mat4 arm = trs(glm::vec3(0), {0, 0, t}, glm::vec3(2));
        const glm::mat4 inst = trs({0, 1, 0}, glm::vec3(0), glm::vec3(1));
        INFO("frame " << frame);
        CHECK(near(seq.scene.instances[0].to_world, base * arm * inst));
        const float s = float(frame) / 10.f;
        CHECK(near(seq.scene.instances[1].to_world,
                   trs({5 * s, 0, 0}, {0, 0.8f * s, 0}, glm::vec3(1))));
        const glm::mat4 inv = glm::inverse(seq.scene.instances[0].to_world);
        CHECK(near(seq.scene.instances[0].to_object, inv, 1e-4f));
    }
}

TEST_CASE("a camera orbit, a camera on a group and keyed lights follow their formulas",
          "[scene_motion]") {
    drtest::TempDir dir;
    const std::string orbit = dir.write(
        "orbit.toml",
        "frames = { count = 5, fps = 2 }\n"
        "camera = { from = [0, 1, 4], at = [0, 0.5, 0], orbit = { axis = [0, 1, 0], rate = 0.9, "
        "center = [0, 0, 0] } }\n"
        "[[lights]]\ntype = \"direct\"\n"
        "direction = { keys = [[0, [0, 1, 0]], [2, [2, 1, 0]]] }\n"
        "[[lights]]\ntype = \"point\"\n"
        "position = { keys = [[0, [0, 3, 0]], [1, [2, 3, 0]]], interpolation = \"step\" }\n"
        "[[meshes]]\nname = \"m\"\nbox = [1, 1, 1]\n");
    Sequence seq = load_sequence(orbit);
    for (int frame : {0, 1, 4}) {
        const float t = seq.settings.time_of(frame);
        pose_scene(seq.scene, t);
        const glm::mat4 r = spin({0, 1, 0}, glm::vec3(0), 0.9f * t);
        INFO("frame " << frame);
        CHECK(glm::length(seq.scene.camera.from - glm::vec3(r * glm::vec4(0, 1, 4, 1))) < 1e-5f);
        CHECK(glm::length(seq.scene.camera.at - glm::vec3(0, 0.5f, 0)) < 1e-5f);
        const glm::vec3 d = glm::normalize(glm::vec3(t, 1, 0));
        CHECK(glm::length(seq.scene.lights[0].direction - d) < 1e-5f);
        CHECK(seq.scene.lights[1].position == (t < 1 ? glm::vec3(0, 3, 0) : glm::vec3(2, 3, 0)));
    }
    const std::string rig = dir.write(
        "rig.toml",
        "frames = { count = 3 }\n"
        "camera = { from = [0, 0, 3], at = [0, 0, 0], up = [0, 1, 0], parent = \"dolly\" }\n"
        "[[groups]]\nname = \"dolly\"\n"
        "translate = { keys = [[0, [0, 0, 0]], [1, [4, 0, 0]]] }\nrotate = { x = 0.25 }\n"
        "[[meshes]]\nname = \"m\"\nbox = [1, 1, 1]\n");
    Sequence r = load_sequence(rig);
    const float t = r.settings.time_of(2);
    pose_scene(r.scene, t);
    const glm::mat4 m = trs({4 * t, 0, 0}, {0.25f, 0, 0}, glm::vec3(1));
    CHECK(glm::length(r.scene.camera.from - glm::vec3(m * glm::vec4(0, 0, 3, 1))) < 1e-5f);
    CHECK(glm::length(r.scene.camera.up - glm::mat3(m) * glm::vec3(0, 1, 0)) < 1e-5f);
}

TEST_CASE("malformed keyed values, spins and groups are one-line errors naming where and what",
          "[scene_motion]") {
    struct Bad {
        const char* what;
        std::string text;
        int line;
        std::string key;
    };
    const std::string mesh = "[[meshes]]\nname = \"a\"\nbox = [1, 1, 1]\n";
    const std::vector<Bad> cases = {
        {"keys out of time order",
         "[camera]\nfrom = { keys = [\n  [1, [0, 0, 5]],\n  [0.5, [0, 0, 4]],\n] }\n" + mesh, 4,
         "camera.from.keys[1]"},
        {"a value of the wrong shape",
         "[camera]\nfrom = { keys = [\n  [0, [0, 0, 5]],\n  [1, [0, 4]],\n] }\n" + mesh, 4,
         "camera.from.keys[1]"},
        {"a key without its value", "[camera]\nfov = { keys = [\n  [0],\n] }\n" + mesh, 3,
         "camera.fov.keys[0]"},
        {"a number out of range", "[camera]\nfov = { keys = [\n  [0, 200],\n] }\n" + mesh, 3,
         "camera.fov.keys[0]"},
        {"a key time out of range",
         "[camera]\nfrom = { keys = [\n  [0, [0, 0, 5]],\n  [1e300, [0, 0, 4]],\n] }\n" + mesh, 4,
         "camera.from.keys[1]"},
        {"keys not an array", "[camera]\nfrom = { keys = 3 }\n" + mesh, 2, "camera.from.keys"},
        {"an empty key list", "[camera]\nat = { keys = [] }\n" + mesh, 2, "camera.at.keys"},
        {"unknown interpolation",
         "[camera]\nup = { keys = [[0, [0, 1, 0]]], interpolation = \"cubic\" }\n" + mesh, 2,
         "camera.up.interpolation"},
        {"tcb without kochanek_bartels",
         "[camera]\nup = { keys = [[0, [0, 1, 0]]], tcb = [0, 0, 0] }\n" + mesh, 2,
         "camera.up.tcb"},
        {"tcb of the wrong count",
         "[camera]\nup = { keys = [[0, [0, 1, 0]]], interpolation = \"kochanek_bartels\", "
         "tcb = [[0, 0, 0], [1, 0, 0]] }\n" +
             mesh,
         2, "camera.up.tcb"},
        {"unknown unit", "[camera]\nup = { keys = [[0, [0, 1, 0]]], unit = \"ticks\" }\n" + mesh, 2,
         "camera.up.unit"},
        {"unknown key in a keyed value",
         "[camera]\nup = { keys = [[0, [0, 1, 0]]], tension = 1 }\n" + mesh, 2,
         "camera.up.tension"},
        {"a camera that looks nowhere at some frame",
         "frames = { count = 3, fps = 10 }\n[camera]\nfrom = { keys = [[0, [0, 0, 5]], [0.2, [0, "
         "0, -5]]] "
         "}\n" +
             mesh,
         2, "camera"},
        {"a rotation key of the wrong shape",
         mesh + "[[instances]]\nmesh = \"a\"\nrotate = { keys = [\n  [0, { axis = [0, 1, 0] }],\n] "
                "}\n",
         7, "instances[0].rotate.keys[0]"},
        {"a zero scale key",
         mesh + "[[instances]]\nmesh = \"a\"\nscale = { keys = [[0, 1],\n  [1, 0]] }\n", 7,
         "instances[0].scale.keys[1]"},
        {"a zero light direction key",
         "[[lights]]\ndirection = { keys = [\n  [0, [0, 0, 0]],\n] }\n" + mesh, 3,
         "lights[0].direction.keys[0]"},
        {"unknown key in a spin",
         mesh + "[[instances]]\nmesh = \"a\"\nspin = { axis = [0, 1, 0], rte = 1 }\n", 6,
         "instances[0].spin.rte"},
        {"a zero spin axis", mesh + "[[instances]]\nmesh = \"a\"\nspin = { axis = [0, 0, 0] }\n", 6,
         "instances[0].spin.axis"},
        {"an unknown parent", mesh + "[[instances]]\nmesh = \"a\"\nparent = \"nobody\"\n", 6,
         "instances[0].parent"},
        {"an unknown group parent", "[[groups]]\nname = \"g\"\nparent = \"h\"\n" + mesh, 3,
         "groups[0].parent"},
        {"a parent cycle",
         "[[groups]]\nname = \"g\"\nparent = \"h\"\n[[groups]]\nname = \"h\"\nparent = \"g\"\n" +
             mesh,
         3, "groups[0].parent"},
        {"a group its own parent", "[[groups]]\nname = \"g\"\nparent = \"g\"\n" + mesh, 3,
         "groups[0].parent"},
        {"two groups of one name", "[[groups]]\nname = \"g\"\n[[groups]]\nname = \"g\"\n" + mesh, 4,
         "groups[1].name"},
        {"an orbit and a parent",
         "[[groups]]\nname = \"g\"\n[camera]\norbit = { rate = 1 }\nparent = \"g\"\n" + mesh, 4,
         "camera.orbit"},
    };
    drtest::TempDir dir;
    for (const Bad& c : cases) {
        INFO(c.what << ":\n" << c.text);
        const std::string path = dir.write("bad.toml", c.text);
        const std::string msg = load_error(path);
        CHECK_THAT(msg, Catch::StartsWith(path + ":" + std::to_string(c.line) + ":"));
        const size_t col_at = path.size() + 1 + std::to_string(c.line).size() + 1;
        REQUIRE(msg.size() > col_at);
        CHECK(std::isdigit(static_cast<unsigned char>(msg[col_at])));
        CHECK_THAT(msg, Catch::Contains(c.key + ":"));
        CHECK(msg.find('\n') == std::string::npos);
    }
}

TEST_CASE("the shipped animated sequences load, move their camera and instances, and render",
          "[scene_motion]") {
    for (const char* name : {"flythrough", "carousel"}) {
        INFO(name);
        Sequence seq =
            load_sequence(std::string(DEFORMRAY_SOURCE_DIR) + "/sequences/" + name + ".toml");
        const int last = seq.settings.last_frame();
        const Image first = render_at(seq, seq.settings.first_frame);
        const CameraSpec cam0 = seq.scene.camera;
        std::vector<glm::mat4> worlds0;
        for (const Instance& inst : seq.scene.instances) worlds0.push_back(inst.to_world);
        const Image later = render_at(seq, last / 2);
        CHECK(first.rgb != later.rgb);
        const bool camera_moved = cam0.from != seq.scene.camera.from;
        bool instance_moved = false;
        for (size_t i = 0; i < worlds0.size(); ++i)
            instance_moved |= worlds0[i] != seq.scene.instances[i].to_world;
        if (std::string(name) == "flythrough") CHECK(camera_moved);
        if (std::string(name) == "carousel") {
            CHECK(instance_moved);
            bool deforms = false;
            for (const MeshObject& obj : seq.scene.meshes) deforms |= obj.animated();
            CHECK(deforms);
        }
    }
}
