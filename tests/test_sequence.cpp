// Sequence files in process: every kind of bad input is an InputError naming file:line:column
// and the key; a minimal file gets the documented defaults; what a full file says ends up in the
// scene (lights, camera, transforms, relative paths). A TOML syntax error is also run through the
// binary: the parser's message reaches stderr as one line.
#include <toml++/toml.h>
#include <catch2/catch.hpp>
#include <cctype>
#include <cmath>

#include "io/sequence.h"
#include "render_support.h"
#include "sequence_support.h"

using namespace dr;
using drtest::load_error;

namespace {

const char* kMesh = "[[meshes]]\nname = \"a\"\nbox = [1, 1, 1]\n";

// What toml++ itself says of `text` read from `path`, placed as load_sequence must place it.
std::string toml_message(const std::string& path, const std::string& text) {
    try {
        (void)toml::parse(text);
    } catch (const toml::parse_error& e) {
        return path + ":" + std::to_string(e.source().begin.line) + ":" +
               std::to_string(e.source().begin.column) + ": " + std::string(e.description());
    }
    return "<the text parses>";
}

struct BadCase {
    const char* what;
    std::string text;
    int line;         // of the offending key
    std::string key;  // as the message must name it
};

std::vector<BadCase> bad_cases() {
    const std::string mesh = kMesh;
    return {
        {"unknown top-level key", "frames = { count = 2 }\nbogus = 1\n" + mesh, 2, "bogus"},
        {"unknown nested key", "[camera]\nfov = 30\nfvo = 3\n" + mesh, 3, "camera.fvo"},
        {"unknown key in an inline table", "\ncamera = { fov = 30, fvo = 3 }\n" + mesh, 2,
         "camera.fvo"},
        {"unknown key in a mesh", mesh + "colour = [1, 0, 0]\n", 4, "meshes[0].colour"},
        {"unknown key in a deformer",
         mesh + "deform = [{ type = \"wave\", amplitude = 0.1 },\n"
                "          { type = \"twist\", rat = 2 }]\n",
         5, "meshes[0].deform[1].rat"},
        {"unknown key in a light", "[[lights]]\ntype = \"point\"\ndirection = [0, 1, 0]\n" + mesh,
         3, "lights[0].direction"},
        {"wrong type", "[output]\npattern = \"f.####.png\"\nwidth = \"big\"\n" + mesh, 3,
         "output.width"},
        {"wrong type: float for an integer", "[frames]\ncount = 2.5\n" + mesh, 2, "frames.count"},
        {"wrong type: table expected", "camera = 3\n" + mesh, 1, "camera"},
        {"wrong type: vector", "[camera]\nfrom = [1, 2]\n" + mesh, 2, "camera.from"},
        {"out of range: frames.count = 0", "[frames]\nfps = 24\ncount = 0\n" + mesh, 3,
         "frames.count"},
        {"out of range: fov", "[camera]\nfov = 180\n" + mesh, 2, "camera.fov"},
        {"out of range: samples", "[output]\nsamples = 0\n" + mesh, 2, "output.samples"},
        {"negative colour", mesh + "color = [1, -0.5, 0]\n", 4, "meshes[0].color"},
        {"missing mesh file", "[[meshes]]\nname = \"a\"\nfile = \"no-such-mesh.off\"\n", 3,
         "meshes[0].file"},
        // Longer than NAME_MAX: the OS cannot even look it up (a fuzzer's find).
        {"mesh file name too long for the OS",
         "[[meshes]]\nname = \"a\"\nfile = \"" + std::string(300, 'u') + ".off\"\n", 3,
         "meshes[0].file"},
        {"generated mesh over the triangle limit",
         "[[meshes]]\nname = \"a\"\nplane = { nu = 30000, nv = 30000 }\n", 3, "meshes[0].plane"},
        {"subdivided mesh over the triangle limit",
         "[[meshes]]\nname = \"a\"\nicosphere = { level = 8 }\nsubdivide = 2\n", 4,
         "meshes[0].subdivide"},
        {"instance of an unknown mesh", mesh + "[[instances]]\nmesh = \"b\"\n", 5,
         "instances[0].mesh"},
        {"unknown builder", "[bvh]\nbuilder = \"fast\"\n" + mesh, 2, "bvh.builder"},
        {"unknown deformer type", mesh + "deform = [{ type = \"melt\" }]\n", 4,
         "meshes[0].deform[0].type"},
        {"bad axis", mesh + "deform = [{ type = \"twist\", axis = \"w\" }]\n", 4,
         "meshes[0].deform[0].axis"},
        {"duplicate mesh name", mesh + "[[meshes]]\nname = \"a\"\nbox = [2, 2, 2]\n", 5,
         "meshes[1].name"},
        {"bad policy", "[bvh]\npolicy = \"every:0\"\n" + mesh, 2, "bvh.policy"},
        {"bad policy in a combination",
         "[bvh]\nleaf_size = 2\npolicy = \"every:4+volume:abc\"\n" + mesh, 3, "bvh.policy"},
        {"bad frame field in the output pattern", "[output]\npattern = \"out/f.%x.png\"\n" + mesh,
         2, "output.pattern"},
        {"camera at == from", "[camera]\nfrom = [1, 1, 1]\nat = [1, 1, 1]\n" + mesh, 3,
         "camera.at"},
    };
}

}  // namespace

TEST_CASE("sequence errors name where and what", "[sequence]") {
    SECTION("sequence errors name file:line:column and the key") {
        drtest::TempDir dir;
        for (const BadCase& c : bad_cases()) {
            INFO(c.what << ":\n" << c.text);
            const std::string path = dir.write("bad.toml", c.text);
            CHECK_THROWS_AS(load_sequence(path), InputError);
            const std::string msg = load_error(path);
            CHECK_THAT(msg, Catch::StartsWith(path + ":" + std::to_string(c.line) + ":"));
            // The column: a positive number right after the line.
            const size_t col_at = path.size() + 1 + std::to_string(c.line).size() + 1;
            CHECK(msg.size() > col_at);
            CHECK(std::isdigit(static_cast<unsigned char>(msg[col_at])));
            CHECK(msg[col_at] != '0');
            CHECK_THAT(msg, Catch::Contains(c.key));
            CHECK(msg.find('\n') == std::string::npos);
        }
    }
    SECTION("a TOML syntax error names file:line:column") {
        drtest::TempDir dir;
        const std::string path =
            dir.write("syntax.toml", std::string(kMesh) + "\n[camera]\nfov = = 3\n");
        CHECK_THROWS_AS(load_sequence(path), InputError);
        CHECK_THAT(load_error(path), Catch::StartsWith(path + ":6:"));
        const std::string path2 =
            dir.write("syntax2.toml", "[camera\nfov = 3\n" + std::string(kMesh));
        CHECK_THAT(load_error(path2), Catch::StartsWith(path2 + ":1:"));
    }
    SECTION("a TOML syntax error is one line: file:line:column and the parser's own message") {
        drtest::TempDir dir;
        const std::string mesh = kMesh;
        for (const std::string& text :
             {mesh + "name = \"b\"\n", mesh + "color = [1, 0\n",
              "[output]\npattern = \"a\\q\"\n" + mesh, "[frames]\ncount = 2\n[frames]\n" + mesh,
              mesh + "box = \"\xff\"\n"}) {
            INFO(text);
            const std::string path = dir.write("syntax.toml", text);
            const std::string expected = toml_message(path, text);
            // The text is bad TOML and the parser says something of it.
            CHECK_THAT(expected, Catch::StartsWith(path + ":") && !Catch::EndsWith(": "));
            CHECK(load_error(path) == expected);
            CHECK(expected.find('\n') == std::string::npos);
        }
    }
    SECTION("sequence errors without a place: no such file, no meshes") {
        drtest::TempDir dir;
        CHECK_THAT(load_error(dir.file("nope.toml")), Catch::Contains("nope.toml"));
        CHECK_THAT(load_error(dir.path().string()), Catch::Contains("directory"));
        const std::string too_long = dir.file(std::string(300, 'n') + ".toml");
        CHECK_THAT(load_error(too_long), Catch::StartsWith(too_long + ": "));
        const std::string empty = dir.write("empty.toml", "frames = { count = 2 }\n");
        CHECK_THAT(load_error(empty), Catch::Contains(empty) && Catch::Contains("meshes"));
    }
}

TEST_CASE("a TOML syntax error reaches the command line as one line and exit 2", "[sequence]") {
    drtest::TempDir dir;
    const std::string text = std::string(kMesh) + "\n[camera]\nfov = = 3\n";
    const std::string path = dir.write("syntax.toml", text);
    for (const char* command : {"render -q ", "verify --chunks 1 ", "plan --chunks 1 "}) {
        const drtest::CliResult r =
            drtest::run_deformray(dir, std::string(command) + drtest::sq(path));
        INFO("deformray " << command << path << "\nstderr: " << r.err);
        CHECK(r.code == 2);
        CHECK(r.out.empty());
        CHECK(r.err == "deformray: " + toml_message(path, text) + "\n");
    }
}

TEST_CASE("sequence defaults and contents", "[sequence]") {
    SECTION("a minimal sequence gets the documented defaults") {
        drtest::TempDir dir;
        const std::string path =
            dir.write("min.toml", "[[meshes]]\nname = \"m\"\nicosphere = {}\n");
        const Sequence seq = load_sequence(path);
        const SequenceSettings& s = seq.settings;
        CHECK(seq.path == path);
        CHECK(s.frame_count == 1);
        CHECK(s.first_frame == 0);
        CHECK(s.last_frame() == 0);
        CHECK(s.fps == 24);
        CHECK(s.width == 800);
        CHECK(s.height == 600);
        CHECK(s.samples == 1);
        CHECK(s.policy == "volume:1.5+every:20");
        CHECK(s.build.strategy == SplitStrategy::sah);
        CHECK(s.build.leaf_size == 16);
        CHECK(s.build.sah_bins == 10);
        // The default pattern, relative to the sequence file's directory.
        CHECK(s.pattern == (dir.path() / "out/frame.####.png").lexically_normal().string());

        const Scene& sc = seq.scene;
        CHECK(sc.camera.fov_degrees == 40.f);
        CHECK(sc.camera.aspect == 0.f);
        CHECK(sc.camera.from == glm::vec3(0, 0, 5));
        CHECK(sc.camera.at == glm::vec3(0, 0, 0));
        CHECK(sc.camera.up == glm::vec3(0, 1, 0));
        CHECK(sc.ambient == glm::vec3(0.1f));
        CHECK(sc.background == glm::vec3(0.05f, 0.07f, 0.1f));
        CHECK(sc.lights.empty());
        REQUIRE(sc.meshes.size() == 1);
        const MeshObject& m = sc.meshes[0];
        CHECK(m.name == "m");
        CHECK(m.mesh.triangle_count() == 20 * 64);  // icosphere level 3
        for (const glm::vec3& p : m.mesh.rest) CHECK(glm::length(p) == Approx(1).margin(1e-5));
        CHECK(m.color == glm::vec3(0.8f));
        CHECK(m.smooth);
        CHECK_FALSE(m.animated());
        // A mesh no instance places appears once, where it is.
        REQUIRE(sc.instances.size() == 1);
        CHECK(sc.instances[0].mesh == 0);
        CHECK(sc.instances[0].to_world == glm::mat4(1));
        // The scene's diagonal: about that of the unit sphere's box.
        CHECK(sc.scale == Approx(2 * std::sqrt(3.f)).epsilon(0.03));
    }
    SECTION("defaults of lights, boxes, tori and frame timing") {
        drtest::TempDir dir;
        const std::string path = dir.write("d.toml",
                                           "frames = { count = 10, start = 5, fps = 10 }\n"
                                           "[[lights]]\n"
                                           "[[lights]]\n"
                                           "type = \"point\"\n"
                                           "[[meshes]]\nname = \"b\"\nbox = [2, 4, 6]\n"
                                           "[[meshes]]\nname = \"t\"\ntorus = {}\n");
        const Sequence seq = load_sequence(path);
        CHECK(seq.settings.first_frame == 5);
        CHECK(seq.settings.last_frame() == 14);
        CHECK(seq.settings.time_of(5) == 0.f);
        CHECK(seq.settings.time_of(8) == Approx(0.3f));
        REQUIRE(seq.scene.lights.size() == 2);
        const Light& sun = seq.scene.lights[0];
        CHECK(sun.type == Light::Type::direct);
        CHECK(sun.direction == glm::vec3(0, 1, 0));
        CHECK(sun.color == glm::vec3(1));
        const Light& point = seq.scene.lights[1];
        CHECK(point.type == Light::Type::point);
        CHECK(point.position == glm::vec3(0));
        CHECK(point.intensity == 1.f);
        REQUIRE(seq.scene.meshes.size() == 2);
        const MeshObject& box = seq.scene.meshes[0];
        CHECK_FALSE(box.smooth);  // boxes default to face normals
        CHECK(box.mesh.triangle_count() == 12);
        Aabb b;
        for (const auto& p : box.mesh.rest) b.grow(p);
        CHECK(b.min == glm::vec3(-1, -2, -3));
        CHECK(b.max == glm::vec3(1, 2, 3));
        const MeshObject& torus = seq.scene.meshes[1];
        CHECK(torus.smooth);
        CHECK(torus.mesh.triangle_count() == 2u * 64 * 32);
        CHECK(seq.scene.instances.size() == 2);
    }
    SECTION("what a sequence says ends up in the scene") {
        drtest::TempDir dir;
        // A mesh file in a subdirectory, named relative to the sequence file.
        std::filesystem::create_directories(dir.path() / "meshes");
        dir.write("meshes/tri.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
        const std::string path = dir.write(
            "full.toml",
            "frames = { count = 3, fps = 30 }\n"
            "output = { pattern = \"../renders/x.%03d.exr\", width = 64, height = 32, samples = 4 "
            "}\n"
            "camera = { fov = 55, aspect = 2, from = [1, 2, 3], at = [0, 1, 0], up = [0, 0, 1] }\n"
            "bvh = { builder = \"midpoint\", leaf_size = 2, bins = 8, policy = \"every:5\" }\n"
            "render = { ambient = [0.2, 0.3, 0.4], background = 0.5 }\n"
            "[[lights]]\n"
            "type = \"sun\"\n"
            "direction = [0, 3, 4]\n"
            "color = [1, 0.5, 0.25]\n"
            "intensity = 2\n"
            "[[lights]]\n"
            "type = \"point\"\n"
            "position = [1, 2, 3]\n"
            "intensity = 7\n"
            "[[meshes]]\n"
            "name = \"tri\"\n"
            "file = \"meshes/tri.off\"\n"
            "color = 0.3\n"
            "normals = \"face\"\n"
            "[[meshes]]\n"
            "name = \"ball\"\n"
            "icosphere = { level = 1, radius = 2 }\n"
            "size = 3\n"
            "deform = [{ type = \"wave\", amplitude = 0.2, wavelength = 1, speed = 2 },\n"
            "          { type = \"twist\" }]\n"
            "[[instances]]\n"
            "mesh = \"ball\"\n"
            "scale = 2\n"
            "rotate = { z = 1.5707963267948966 }\n"
            "translate = [1, 0, 0]\n"
            "[[instances]]\n"
            "mesh = \"ball\"\n"
            "scale = [1, 2, 3]\n"
            "rotate = [0, 0, 0]\n");
        const Sequence seq = load_sequence(path);
        const SequenceSettings& s = seq.settings;
        CHECK(s.frame_count == 3);
        CHECK(s.fps == 30);
        CHECK(s.pattern == (dir.path().parent_path() / "renders/x.%03d.exr").string());
        CHECK(s.width == 64);
        CHECK(s.height == 32);
        CHECK(s.samples == 4);
        CHECK(s.build.strategy == SplitStrategy::midpoint);
        CHECK(s.build.leaf_size == 2);
        CHECK(s.build.sah_bins == 8);
        CHECK(s.policy == "every:5");
        const Scene& sc = seq.scene;
        CHECK(sc.camera.fov_degrees == 55.f);
        CHECK(sc.camera.aspect == 2.f);
        CHECK(sc.camera.from == glm::vec3(1, 2, 3));
        CHECK(sc.camera.at == glm::vec3(0, 1, 0));
        CHECK(sc.camera.up == glm::vec3(0, 0, 1));
        CHECK(sc.ambient == glm::vec3(0.2f, 0.3f, 0.4f));
        CHECK(sc.background == glm::vec3(0.5f));
        REQUIRE(sc.lights.size() == 2);
        CHECK(sc.lights[0].type == Light::Type::direct);
        CHECK(glm::length(sc.lights[0].direction - glm::vec3(0, 0.6f, 0.8f)) < 1e-6f);
        CHECK(glm::length(sc.lights[0].color - glm::vec3(2, 1, 0.5f)) < 1e-6f);  // times intensity
        CHECK(sc.lights[1].type == Light::Type::point);
        CHECK(sc.lights[1].position == glm::vec3(1, 2, 3));
        CHECK(sc.lights[1].intensity == 7.f);
        CHECK(sc.lights[1].color == glm::vec3(1));

        REQUIRE(sc.meshes.size() == 2);
        const MeshObject& tri = sc.meshes[0];
        CHECK(tri.mesh.triangle_count() == 1);
        CHECK(tri.color == glm::vec3(0.3f));
        CHECK_FALSE(tri.smooth);
        CHECK_FALSE(tri.animated());
        const MeshObject& ball = sc.meshes[1];
        CHECK(ball.deformers.size() == 2);
        CHECK(ball.smooth);
        // size = 3: the rest pose is centred and its largest extent is 3.
        Aabb b;
        for (const auto& p : ball.mesh.rest) b.grow(p);
        const glm::vec3 e = b.extent();
        CHECK(std::max({e.x, e.y, e.z}) == Approx(3).epsilon(1e-6));
        CHECK(glm::length(b.center()) < 1e-5f);

        // Instances in file order, then the unplaced mesh once at the origin.
        REQUIRE(sc.instances.size() == 3);
        CHECK(sc.instances[0].mesh == 1);
        CHECK(sc.instances[1].mesh == 1);
        CHECK(sc.instances[2].mesh == 0);
        CHECK(sc.instances[2].to_world == glm::mat4(1));
        // Scale, then rotation, then translation: (1, 0, 0) -> (2, 0, 0) -> (0, 2, 0) -> (1, 2, 0).
        const glm::vec3 p = glm::vec3(sc.instances[0].to_world * glm::vec4(1, 0, 0, 1));
        CHECK(glm::length(p - glm::vec3(1, 2, 0)) < 1e-5f);
        const glm::vec3 q = glm::vec3(sc.instances[1].to_world * glm::vec4(1, 1, 1, 1));
        CHECK(glm::length(q - glm::vec3(1, 2, 3)) < 1e-6f);
        // The derived matrices.
        const glm::mat4 id = sc.instances[0].to_world * sc.instances[0].to_object;
        for (int c = 0; c < 4; ++c)
            for (int r = 0; r < 4; ++r) CHECK(id[c][r] == Approx(c == r ? 1 : 0).margin(1e-6));
    }
}
