// Mesh loading (OFF, OBJ, PLY, STL through OpenMesh) keeps file order and reports every bad file
// as an InputError naming it; the rays file format.
#include <catch2/catch.hpp>
#include <filesystem>

#include "io/file_checks.h"
#include "io/mesh_io.h"
#include "io/rays_file.h"
#include "test_support.h"

using namespace dr;

namespace {

// Asserts that loading `path` throws an InputError whose message names the path.
void require_input_error(const std::string& path) {
    INFO("loading " << path);
    try {
        (void)load_mesh(path);
        FAIL("no InputError thrown");
    } catch (const InputError& e) {
        INFO("message: " << e.what());
        CHECK_THAT(e.what(), Catch::Contains(path));
    }
}

std::vector<glm::uvec3> uvecs(std::initializer_list<glm::uvec3> l) {
    return l;
}

const char* kCubeOff =
    "OFF\n"
    "8 6 0\n"
    "-1 -1 -1\n1 -1 -1\n1 1 -1\n-1 1 -1\n-1 -1 1\n1 -1 1\n1 1 1\n-1 1 1\n"
    "4 0 3 2 1\n4 4 5 6 7\n4 0 1 5 4\n4 1 2 6 5\n4 2 3 7 6\n4 3 0 4 7\n";

}  // namespace

TEST_CASE("OFF polygons are triangulated as fans in file order", "[io]") {
    drtest::TempDir dir;
    // A quad 0-1-2-3 and a pentagon 2-4-5-6-3 that shares the edge 2-3 with it.
    const std::string path = dir.write("polys.off",
                                       "OFF\n"
                                       "7 2 0\n"
                                       "0 0 0\n"
                                       "1 0 0\n"
                                       "1 1 0\n"
                                       "0 1 0\n"
                                       "2 0.5 0\n"
                                       "2 1.5 0\n"
                                       "1 2 0\n"
                                       "4 0 1 2 3\n"
                                       "5 2 4 5 6 3\n");
    const TriangleMesh m = load_mesh(path);
    CHECK(m.vertex_count() == 7);
    CHECK(m.indices == uvecs({{0, 1, 2}, {0, 2, 3}, {2, 4, 5}, {2, 5, 6}, {2, 6, 3}}));
    REQUIRE(m.rest.size() == 7);
    CHECK(m.rest[4] == glm::vec3(2, 0.5f, 0));
    CHECK(m.rest[6] == glm::vec3(1, 2, 0));
    CHECK(m.current == m.rest);
}

TEST_CASE("faces OpenMesh cannot link (non-manifold) keep their ids", "[io]") {
    drtest::TempDir dir;
    // Three triangles on the edge 0-1 (non-manifold), then one more elsewhere.
    const std::string path = dir.write("fin.off",
                                       "OFF\n6 4 0\n"
                                       "0 0 0\n1 0 0\n0 1 0\n0 -1 0\n0 0 1\n5 5 5\n"
                                       "3 0 1 2\n3 1 0 3\n3 0 1 4\n3 2 5 4\n");
    const TriangleMesh m = load_mesh(path);
    CHECK(m.indices == uvecs({{0, 1, 2}, {1, 0, 3}, {0, 1, 4}, {2, 5, 4}}));
    // Whatever OpenMesh does internally, the indexed positions are the file's.
    REQUIRE(m.rest.size() >= 6);
    CHECK(m.rest[5] == glm::vec3(5, 5, 5));
    CHECK(m.rest[3] == glm::vec3(0, -1, 0));
}

TEST_CASE("OFF, OBJ, PLY and STL of a cube load with the right triangle counts", "[io]") {
    drtest::TempDir dir;
    const Aabb cube{glm::vec3(-1), glm::vec3(1)};
    SECTION("OFF") {
        const TriangleMesh m = load_mesh(dir.write("cube.off", kCubeOff));
        CHECK(m.triangle_count() == 12);
        CHECK(m.vertex_count() == 8);
        CHECK(m.bounds() == cube);
        // The first quad 0 3 2 1 becomes (0 3 2), (0 2 1).
        CHECK(m.indices[0] == glm::uvec3(0, 3, 2));
        CHECK(m.indices[1] == glm::uvec3(0, 2, 1));
    }
    SECTION("OBJ") {
        const TriangleMesh m =
            load_mesh(dir.write("cube.obj",
                                "# cube\n"
                                "v -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\n"
                                "v -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n"
                                "f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\n"
                                "f 4 1 5 8\n"));
        CHECK(m.triangle_count() == 12);
        CHECK(m.vertex_count() == 8);
        CHECK(m.bounds() == cube);
        CHECK(m.indices[0] == glm::uvec3(0, 3, 2));
    }
    SECTION("PLY (ascii)") {
        const TriangleMesh m =
            load_mesh(dir.write("cube.ply",
                                "ply\nformat ascii 1.0\ncomment a cube\n"
                                "element vertex 8\nproperty float x\nproperty float y\n"
                                "property float z\nelement face 6\n"
                                "property list uchar int vertex_indices\nend_header\n"
                                "-1 -1 -1\n1 -1 -1\n1 1 -1\n-1 1 -1\n"
                                "-1 -1 1\n1 -1 1\n1 1 1\n-1 1 1\n"
                                "4 0 3 2 1\n4 4 5 6 7\n4 0 1 5 4\n4 1 2 6 5\n4 2 3 7 6\n"
                                "4 3 0 4 7\n"));
        CHECK(m.triangle_count() == 12);
        CHECK(m.vertex_count() == 8);
        CHECK(m.bounds() == cube);
        CHECK(m.indices[0] == glm::uvec3(0, 3, 2));
    }
    SECTION("STL (ascii)") {
        // A tetrahedron: 4 facets.
        std::string stl = "solid tet\n";
        const float v[4][3] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
        const int f[4][3] = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
        for (const auto& t : f) {
            stl += "facet normal 0 0 0\nouter loop\n";
            for (int k : t)
                stl += "vertex " + std::to_string(v[k][0]) + " " + std::to_string(v[k][1]) + " " +
                       std::to_string(v[k][2]) + "\n";
            stl += "endloop\nendfacet\n";
        }
        stl += "endsolid tet\n";
        const TriangleMesh m = load_mesh(dir.write("tet.stl", stl));
        CHECK(m.triangle_count() == 4);
        CHECK(m.bounds() == Aabb{glm::vec3(0), glm::vec3(1)});
        // Every triangle is one of the file's facets, in file order.
        for (size_t i = 0; i < 4 && i < m.triangle_count(); ++i) {
            INFO("facet " << i);
            const glm::uvec3 t = m.indices[i];
            for (int k = 0; k < 3; ++k) {
                const glm::vec3 p = m.rest[t[k]];
                CHECK(p == glm::vec3(v[f[i][k]][0], v[f[i][k]][1], v[f[i][k]][2]));
            }
        }
    }
}

TEST_CASE("bad mesh files are InputErrors naming the file", "[io]") {
    drtest::TempDir dir;
    SECTION("missing file") {
        require_input_error(dir.file("nope.off"));
    }
    SECTION("a directory") {
        std::filesystem::create_directories(dir.file("meshdir.off"));
        require_input_error(dir.file("meshdir.off"));
        require_input_error(dir.path().string());
    }
    SECTION("empty file") {
        require_input_error(dir.write("empty.off", ""));
    }
    SECTION("text that is not a mesh") {
        require_input_error(dir.write("x.off", "hello\n"));
        require_input_error(dir.write("x.obj", "hello\n"));
        require_input_error(dir.write("x.ply", "hello\n"));
        require_input_error(dir.write("x.stl", "hello\n"));
    }
    SECTION("zero faces") {
        require_input_error(dir.write("nofaces.off", "OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n"));
        require_input_error(dir.write("nofaces.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"));
    }
    SECTION("NaN coordinate") {
        // (OFF with NaN: see the test of malformed files below.)
        require_input_error(dir.write("nan.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n"));
        require_input_error(dir.write("nan.ply",
                                      "ply\nformat ascii 1.0\nelement vertex 3\n"
                                      "property float x\nproperty float y\nproperty float z\n"
                                      "element face 1\nproperty list uchar int vertex_indices\n"
                                      "end_header\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n"));
        require_input_error(dir.write("nan.stl",
                                      "solid t\nfacet normal 0 0 0\nouter loop\nvertex 0 0 0\n"
                                      "vertex nan 0 0\nvertex 0 1 0\nendloop\nendfacet\n"
                                      "endsolid t\n"));
    }
    SECTION("infinite coordinate") {
        require_input_error(dir.write("inf.obj", "v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n"));
    }
    SECTION("vertex index out of range") {
        require_input_error(dir.write("range.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n"));
        require_input_error(dir.write(
            "range2.off", "OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n4 1 3 2 4\n"));
        require_input_error(dir.write("range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"));
    }
    SECTION("unsupported extension") {
        require_input_error(dir.write("cube.xyz", kCubeOff));
        require_input_error(dir.write("cube", kCubeOff));
    }
}

TEST_CASE("malformed ASCII meshes are InputErrors, never silently wrong geometry", "[io]") {
    // OpenMesh's ASCII OFF reader ignores stream failures: after a bad number it keeps going with
    // stale or uninitialised values (its result then depends on what was loaded before), and
    // its OBJ reader drops a vertex line it cannot parse, shifting the ids of later vertices.
    // load_mesh must still report every one of these as an InputError naming the file.
    drtest::TempDir dir;
    const std::string good = dir.write("good.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
    struct Bad {
        std::string name, file, text;
    };
    const std::vector<Bad> bads = {
        {"NaN coordinate", "nan.off", "OFF\n3 1 0\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n"},
        {"junk after a number", "junk.off", "OFF\n3 1 0\n0 0 0\n1x 0 0\n0 1 0\n3 0 1 2\n"},
        {"a coordinate out of float range", "big.off",
         "OFF\n3 1 0\n0 0 0\n1e999 0 0\n0 1 0\n3 0 1 2\n"},
        {"fewer vertices than the header says", "short_v.off",
         "OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"},
        {"fewer faces than the header says", "short_f.off",
         "OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"},
        // Flavoured OFF goes to OpenMesh, which allocated what a face's corner count said.
        {"a flavoured OFF face with a corner count far beyond its line", "corners.off",
         "NOFF\n3 1 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n4444444444 0 1 2\n"},
        {"a flavoured OFF face with an index out of range", "index.off",
         "COFF\n3 1 0\n0 0 0 1 0 0 1\n1 0 0 1 0 0 1\n0 1 0 1 0 0 1\n3 0 1 3\n"},
        {"a flavoured OFF with fewer faces than the header says", "short_nf.off",
         "NOFF\n3 2 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n"},
        // Counts whose sum wraps around in 64 bits.
        {"vertex and face counts beyond any file", "huge.off",
         "OFF\n9223372036854775807 9223372036854775807 0\n0 0 0\n3 0 0 0\n"},
        {"homogeneous coordinates (4OFF)", "homogeneous.off",
         "4OFF\n3 1 0\n0 0 0 1\n1 0 0 1\n0 1 0 1\n3 0 1 2\n"},
        {"a flavoured OFF vertex without a position", "short_vertex.off",
         "NOFF\n3 1 0\n0 0\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n"},
        {"an OBJ vertex that is not a number", "nan4.obj",
         "v 0 0 0\nv nan 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n"},
    };
    for (const Bad& b : bads) {
        INFO(b.name);
        (void)load_mesh(good);  // the reader's state after an ordinary load
        const std::string path = dir.write(b.file, b.text);
        try {
            const TriangleMesh m = load_mesh(path);
            std::ostringstream got;
            for (const glm::vec3& p : m.rest) got << "(" << p.x << " " << p.y << " " << p.z << ") ";
            FAIL_CHECK("loaded without an error: " << m.triangle_count() << " triangles, vertices "
                                                   << got.str());
        } catch (const InputError& e) {
            CHECK_THAT(e.what(), Catch::Contains(path));
        }
    }
}

TEST_CASE("flavoured OFF (texture coordinates, colours, normals) loads as plain OFF does", "[io]") {
    drtest::TempDir dir;
    const std::vector<std::pair<std::string, std::string>> files = {
        {"normals.off",
         "NOFF\n4 2 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n1 1 0 0 0 1\n"
         "3 0 1 2\n3 1 3 2\n"},
        {"colours.off",
         "COFF\n4 1 0\n0 0 0 1 0 0 1\n1 0 0 1 0 0 1\n0 1 0 1 0 0 1\n"
         "1 1 0 1 0 0 1\n4 0 1 3 2\n"},
        // What OpenMesh's own reader gets wrong: counts on the header line, colours as floats,
        // comments, and face colours after the indices.
        {"counts_on_header.off",
         "NOFF 4 2 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n1 1 0 0 0 1\n"
         "3 0 1 2\n3 1 3 2\n"},
        {"float_colours.off",
         "COFF\n4 1 0\n0 0 0 0.5 0.1 0 1\n1 0 0 0.5 0.1 0 1\n0 1 0 0.5 0.1 0 1\n"
         "1 1 0 0.5 0.1 0 1\n4 0 1 3 2 255 0 0\n"},
        {"comments.off",
         "# made by hand\nSTCNOFF\n# counts\n4 2 0\n0 0 0 0.1 0.2 0.3 1 0 0 1 0.5 0.5\n"
         "1 0 0 0.1 0.2 0.3 1 0 0 1 0.5 0.5\n0 1 0 0.1 0.2 0.3 1 0 0 1 0.5 0.5\n"
         "1 1 0 0.1 0.2 0.3 1 0 0 1 0.5 0.5 # the last vertex\n3 0 1 2\n3 1 3 2\n"},
    };
    for (const auto& [name, text] : files) {
        INFO(name);
        const TriangleMesh m = load_mesh(dir.write(name, text));
        CHECK(m.vertex_count() == 4);
        REQUIRE(m.triangle_count() == 2);
        CHECK(m.rest[3] == glm::vec3(1, 1, 0));
    }
}

TEST_CASE("OBJ faces keep their positions whatever else the line carries", "[io]") {
    // Texture and normal indices, relative (negative) indices and trailing comments on face
    // lines; vertex colours after the position.
    drtest::TempDir dir;
    const TriangleMesh m =
        load_mesh(dir.write("extras.obj",
                            "v 0 0 0 1 0 0\nv 1 0 0\nvt 0 0\nvn 0 0 1\nv 0 1 0\nv 1 1 0 # last\n"
                            "f 1/1/1 2//1 3/1 # first\nf -3 -1 -2\n"));
    CHECK(m.indices == uvecs({{0, 1, 2}, {1, 3, 2}}));
    CHECK(m.rest[0] == glm::vec3(0, 0, 0));
    CHECK(m.rest[3] == glm::vec3(1, 1, 0));
}

TEST_CASE("an OBJ face line without corners is an InputError, not an abort", "[io]") {
    // OpenMesh's OBJ reader asserts on these (found by fuzz_mesh).
    drtest::TempDir dir;
    const char nul_face[] = "f \0 1 2 3\n";
    for (const std::string& face : {std::string("f\n"), std::string("f # a comment\n"),
                                    std::string(nul_face, sizeof nul_face - 1)}) {
        INFO(face);
        const std::string path = dir.write("f.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n" + face);
        try {
            (void)load_mesh(path);
            FAIL_CHECK("loaded");
        } catch (const InputError& e) {
            CHECK_THAT(e.what(), Catch::Contains(path + ":4"));
        }
    }
}

TEST_CASE("a quoted token with control bytes is escaped in the error line", "[io]") {
    drtest::TempDir dir;
    const char text[] = "OFF\n3 1 0\n0 0 0\n1 \xff\x01\x00z 0\n0 1 0\n3 0 1 2\n";
    const std::string path = dir.write("bytes.off", std::string(text, sizeof text - 1));
    try {
        (void)load_mesh(path);
        FAIL("loaded");
    } catch (const InputError& e) {
        const std::string what = e.what();
        CHECK_THAT(what, Catch::Contains(path + ":4: '\\xff\\x01\\x00z' is not a finite number"));
        for (const unsigned char c : what.substr(path.size())) CHECK((c >= 0x20 && c < 0x7f));
    }
}

TEST_CASE("OFF comment lines are skipped", "[io]") {
    // Geomview's OFF allows '#' comments; OpenMesh's OFF reader does not skip them, so a
    // commented file reads as garbage. (The comment is kept below the counts line on purpose:
    // one above it leaves OpenMesh's face count uninitialised, which could loop for ages.)
    drtest::TempDir dir;
    const std::string path =
        dir.write("c.off", "OFF\n3 1 0\n# made by hand\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
    TriangleMesh m;
    REQUIRE_NOTHROW(m = load_mesh(path));
    CHECK(m.indices == uvecs({{0, 1, 2}}));
    CHECK(m.rest[2] == glm::vec3(0, 1, 0));
}

TEST_CASE("the armadillo asset loads with 52000 triangles", "[io]") {
    const std::string path = std::string(DEFORMRAY_SOURCE_DIR) + "/assets/meshes/armadillo.off";
    if (!std::filesystem::exists(path)) {
        WARN("skipped: " << path << " is missing (tools/get-meshes.sh fetches it)");
        return;
    }
    const TriangleMesh m = load_mesh(path);
    CHECK(m.triangle_count() == 52000);
    CHECK(m.vertex_count() == 26002);
    CHECK_NOTHROW(check_mesh(m, path));
    const Bvh bvh = build_bvh(m);
    CHECK(validate(bvh, triangle_boxes(m)).empty());
}

TEST_CASE("check_mesh rejects what a generator or loader must never produce", "[io]") {
    TriangleMesh m = make_box(1, 1, 1);
    CHECK_NOTHROW(check_mesh(m, "box"));
    TriangleMesh bad = m;
    bad.indices[3].y = 8;
    CHECK_THROWS_WITH(check_mesh(bad, "SRC"), Catch::Contains("SRC"));
    bad = m;
    bad.rest[2].z = std::numeric_limits<float>::quiet_NaN();
    CHECK_THROWS_AS(check_mesh(bad, "SRC"), InputError);
    bad = m;
    bad.indices.clear();
    CHECK_THROWS_AS(check_mesh(bad, "SRC"), InputError);
}

TEST_CASE("load_rays: comments, blank lines, optional tmax", "[io]") {
    drtest::TempDir dir;
    const std::string path = dir.write("r.rays",
                                       "# header comment\n"
                                       "\n"
                                       "   \t  \n"
                                       "0 0 -5 0 0 1\n"
                                       "1.5 -2 +3e1 -0 0.25 -1 7.5   # trailing comment\n"
                                       "\t1 2 3 4 5 6\r\n"
                                       "# the end\n");
    const std::vector<Ray> rays = load_rays(path);
    REQUIRE(rays.size() == 3);
    CHECK(rays[0].origin == glm::vec3(0, 0, -5));
    CHECK(rays[0].dir == glm::vec3(0, 0, 1));
    CHECK(std::isinf(rays[0].tmax));
    CHECK(rays[0].tmin == 0.f);
    CHECK(rays[1].origin == glm::vec3(1.5f, -2, 30));
    CHECK(rays[1].dir == glm::vec3(-0.f, 0.25f, -1));
    CHECK(std::signbit(rays[1].dir.x));
    CHECK(rays[1].tmax == 7.5f);
    CHECK(rays[2].origin == glm::vec3(1, 2, 3));
    CHECK(rays[2].dir == glm::vec3(4, 5, 6));
    // Decimal round trip is exact (from_chars is correctly rounded).
    const std::string exact = dir.write("exact.rays", "0.1 0.2 0.3 0.70710677 -0.70710677 1e-7\n");
    const std::vector<Ray> e = load_rays(exact);
    REQUIRE(e.size() == 1);
    CHECK(e[0].origin == glm::vec3(0.1f, 0.2f, 0.3f));
    CHECK(e[0].dir == glm::vec3(0.70710677f, -0.70710677f, 1e-7f));
    // An empty file is zero rays.
    CHECK(load_rays(dir.write("none.rays", "# nothing\n")).empty());
}

TEST_CASE("load_rays: a malformed line is an InputError naming path:line", "[io]") {
    drtest::TempDir dir;
    const std::string good = "0 0 0 0 0 1\n";
    struct Bad {
        std::string name, line;
    };
    const std::vector<Bad> bads = {
        {"too few numbers", "0 0 0 0 0"},          {"too many numbers", "0 0 0 0 0 1 2 3"},
        {"junk after a number", "0 0 0 0 0 1.0x"}, {"a word", "0 0 zero 0 0 1"},
        {"zero direction", "1 2 3 0 0 0"},         {"non-finite origin", "nan 0 0 0 0 1"},
        {"infinite direction", "0 0 0 inf 0 1"},   {"zero tmax", "0 0 0 0 0 1 0"},
        {"negative tmax", "0 0 0 0 0 1 -1"},       {"NaN tmax", "0 0 0 0 0 1 nan"},
    };
    for (const Bad& b : bads) {
        INFO(b.name << ": '" << b.line << "'");
        // Two good lines, a comment and a blank, then the bad one on line 5.
        const std::string path =
            dir.write("bad.rays", good + "# c\n" + good + "\n" + b.line + "\n" + good);
        try {
            (void)load_rays(path);
            FAIL_CHECK("no InputError thrown");
        } catch (const InputError& e) {
            INFO("message: " << e.what());
            CHECK_THAT(e.what(), Catch::Contains(path + ":5"));
        }
    }
    // An infinite tmax is allowed (it is the default).
    const std::vector<Ray> r = load_rays(dir.write("inf.rays", "0 0 0 0 0 1 inf\n"));
    REQUIRE(r.size() == 1);
    CHECK(std::isinf(r[0].tmax));
    // A missing file and a directory name the path.
    CHECK_THROWS_WITH(load_rays(dir.file("missing.rays")),
                      Catch::Contains(dir.file("missing.rays")));
    CHECK_THROWS_AS(load_rays(dir.path().string()), InputError);
}

TEST_CASE("terminal_safe escapes control characters and broken UTF-8, and keeps the rest", "[io]") {
    CHECK(terminal_safe("plain ascii: a.off:3: expected 3 numbers") ==
          "plain ascii: a.off:3: expected 3 numbers");
    CHECK(terminal_safe(std::string("a\x1b[2Jb\n\r\t\x7f", 10)) ==
          "a\\x1b[2Jb\\x0a\\x0d\\x09\\x7f");
    CHECK(terminal_safe(std::string("nul\0end", 7)) == "nul\\x00end");
    // Valid UTF-8 stays: two-, three- and four-byte characters.
    const std::string accents = "caf\xc3\xa9 \xe2\x82\xac \xf0\x9f\x90\x87.off";
    CHECK(terminal_safe(accents) == accents);
    // C1 controls (U+0085, U+009B: a one-character CSI), overlong forms, surrogates, a stray
    // continuation byte, a truncated sequence and bytes no UTF-8 uses are escaped byte by byte.
    CHECK(terminal_safe("\xc2\x85|\xc2\x9b") == "\\xc2\\x85|\\xc2\\x9b");
    CHECK(terminal_safe("\xc0\xaf|\xe0\x80\xaf") == "\\xc0\\xaf|\\xe0\\x80\\xaf");
    CHECK(terminal_safe("\xed\xa0\x80") == "\\xed\\xa0\\x80");
    CHECK(terminal_safe("\x80|\xe2\x82|\xff\xfe") == "\\x80|\\xe2\\x82|\\xff\\xfe");
    CHECK(terminal_safe("\xf4\x90\x80\x80") == "\\xf4\\x90\\x80\\x80");  // past U+10FFFF
    // Text that printable() escaped already is left as it is.
    const std::string raw("tok\x01\xff", 5);
    CHECK(terminal_safe(printable(raw)) == printable(raw));
    CHECK(terminal_safe(terminal_safe(raw)) == terminal_safe(raw));
}
