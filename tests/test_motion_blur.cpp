// Motion blur at the scene level: the shutter keys of sequence files and their errors, sample
// times stratified over the shutter, and each animated mesh's positions and normals at the
// shutter's steps against the deformers and normals recomputed from scratch.
#include <catch2/catch.hpp>
#include <set>
#include <string>
#include <vector>

#include "io/sequence.h"
#include "render/render.h"
#include "scene/frame_update.h"
#include "test_support.h"

using namespace dr;

namespace {

const char* kBall =
    "[[lights]]\ntype = \"direct\"\ndirection = [-1, 2, 1]\n"
    "[[meshes]]\nname = \"ball\"\nicosphere = { level = 2 }\n"
    "deform = [{ type = \"wave\", amplitude = 0.2, wavelength = 0.7, speed = 3 }]\n";

std::string load_error(const std::string& path) {
    try {
        load_sequence(path);
    } catch (const InputError& e) {
        return e.what();
    }
    return "<no error>";
}

}  // namespace

TEST_CASE("camera.shutter and camera.motion_steps default to a sharp frame and read as written",
          "[motion_blur]") {
    drtest::TempDir dir;
    const Sequence plain = load_sequence(dir.write("plain.toml", kBall));
    CHECK(plain.scene.shutter.open == 0.f);
    CHECK(plain.scene.shutter.close == 0.f);
    CHECK(plain.scene.shutter.steps == 2);
    CHECK(!plain.scene.shutter.blurs());
    const Sequence blur = load_sequence(
        dir.write("blur.toml",
                  "frames = { fps = 12 }\ncamera = { shutter = [-0.25, 0.5], motion_steps = 4 }\n" +
                      std::string(kBall)));
    const Shutter& s = blur.scene.shutter;
    CHECK(s.open == -0.25f);
    CHECK(s.close == 0.5f);
    CHECK(s.steps == 4);
    CHECK(s.blurs());
    // Step s is at open + s / (steps - 1) * (close - open) frames from the frame's time.
    CHECK(s.step_time(1.f, 0) == Approx(1.f - 0.25f / 12));
    CHECK(s.step_time(1.f, 1) == Approx(1.f));
    CHECK(s.step_time(1.f, 3) == Approx(1.f + 0.5f / 12));
}

TEST_CASE("bad shutter keys are one-line errors naming the key", "[motion_blur]") {
    drtest::TempDir dir;
    struct Bad {
        std::string camera, key, what;
    };
    const std::vector<Bad> cases = {
        {"shutter = [0.5, 0.25]", "camera.shutter", "close must not come before open"},
        {"shutter = [0.5]", "camera.shutter", "expected [open, close]"},
        {"shutter = 0.5", "camera.shutter", "expected [open, close]"},
        {"shutter = [0, \"a\"]", "camera.shutter", "expected [open, close]"},
        {"shutter = [-2, 0]", "camera.shutter", "from -1 to 1"},
        {"motion_steps = 1", "camera.motion_steps", "from 2 to 64"},
        {"motion_steps = 65", "camera.motion_steps", "from 2 to 64"},
        {"motion_steps = 2.5", "camera.motion_steps", "whole number"},
    };
    for (const Bad& b : cases) {
        INFO(b.camera);
        const std::string path =
            dir.write("bad.toml", "[camera]\n" + b.camera + "\n" + std::string(kBall));
        const std::string e = load_error(path);
        CHECK(e.find(path + ":2:") == 0);
        CHECK(e.find(b.key + ":") != std::string::npos);
        CHECK(e.find(b.what) != std::string::npos);
        CHECK(e.find('\n') == std::string::npos);
    }
}

TEST_CASE("sample times put one sample in each stratum of the shutter", "[motion_blur]") {
    for (uint32_t n : {1u, 2u, 3u, 7u, 16u, 33u, 100u}) {
        INFO(n << " samples");
        for (uint32_t pixel = 0; pixel < 40; ++pixel) {
            std::set<uint32_t> strata;
            for (uint32_t k = 0; k < n; ++k) {
                const float t = sample_time(pixel % 7, pixel / 7, 3, k, n);
                REQUIRE(t >= 0.f);
                REQUIRE(t < 1.f);
                strata.insert(uint32_t(t * float(n)));
                CHECK(t == sample_time(pixel % 7, pixel / 7, 3, k, n));
            }
            CHECK(strata.size() == n);
        }
    }
    // The order of the strata differs between pixels and frames.
    std::set<std::vector<uint32_t>> orders;
    for (uint32_t frame = 0; frame < 4; ++frame)
        for (uint32_t x = 0; x < 4; ++x) {
            std::vector<uint32_t> order;
            for (uint32_t k = 0; k < 8; ++k)
                order.push_back(uint32_t(sample_time(x, 0, frame, k, 8) * 8));
            orders.insert(order);
        }
    CHECK(orders.size() > 8);
}

TEST_CASE("a blurred frame's steps are the deformers at each step's time, with their normals",
          "[motion_blur]") {
    drtest::TempDir dir;
    for (const char* normals : {"smooth", "face"}) {
        INFO("normals " << normals);
        Sequence seq = load_sequence(dir.write(
            "blur.toml",
            "frames = { fps = 10 }\ncamera = { shutter = [-0.5, 0.5], motion_steps = 3 }\n" +
                std::string(kBall) + "normals = \"" + normals + "\"\n"));
        MeshObject& obj = seq.scene.meshes[0];
        const float t = seq.settings.time_of(2);
        move_mesh_steps(obj, t, seq.scene.shutter);
        REQUIRE(obj.step_positions.size() == 3);
        REQUIRE(obj.step_normals.size() == 3);
        for (int s = 0; s < 3; ++s) {
            std::vector<glm::vec3> expect(obj.mesh.rest.size());
            const float ts = t + (-0.5f + 0.5f * float(s)) / 10.f;
            anim::deform(obj.mesh.rest, obj.rest_info, obj.deformers, ts, expect);
            CHECK(drtest::max_error(obj.step_positions[size_t(s)], expect) <= 1e-6f);
            // Normals from scratch: the mesh moved to the step, its normals recomputed.
            obj.mesh.current.swap(expect);
            update_normals(obj);
            CHECK(obj.normals == obj.step_normals[size_t(s)]);
            obj.mesh.current.swap(expect);
        }
        // The steps differ: the wave moves across the shutter.
        CHECK(obj.step_positions[0] != obj.step_positions[2]);
    }
}
