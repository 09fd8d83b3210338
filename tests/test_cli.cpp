// The deformray binary from outside: raycast's output format, agreement with in-process brute
// force, --build-on, and exit status 2 with one clear line for every kind of bad input.
#include <sys/wait.h>

#include <catch2/catch.hpp>
#include <cstdio>
#include <cstdlib>

#include "io/mesh_io.h"
#include "io/rays_file.h"
#include "test_support.h"

using namespace dr;

namespace {

struct Run {
    int code = -1;
    std::string out, err;
};

// Runs the CLI with `args` (already quoted where needed), capturing stdout and stderr.
Run run_cli(const drtest::TempDir& dir, const std::string& args) {
    static int counter = 0;
    const std::string tag = std::to_string(counter++);
    const std::string out = dir.file("stdout" + tag), err = dir.file("stderr" + tag);
    const std::string cmd =
        std::string("'") + DEFORMRAY_BIN + "' " + args + " >'" + out + "' 2>'" + err + "'";
    const int status = std::system(cmd.c_str());
    Run r;
    r.code = (status != -1 && WIFEXITED(status)) ? WEXITSTATUS(status) : -1;
    r.out = drtest::read_text(out);
    r.err = drtest::read_text(err);
    return r;
}

std::string q(const std::string& s) {
    return "'" + s + "'";
}

std::string off_text(const TriangleMesh& m) {
    std::string s = "OFF\n" + std::to_string(m.vertex_count()) + " " +
                    std::to_string(m.triangle_count()) + " 0\n";
    char buf[128];
    for (const glm::vec3& p : m.current) {
        std::snprintf(buf, sizeof buf, "%.9g %.9g %.9g\n", p.x, p.y, p.z);
        s += buf;
    }
    for (const glm::uvec3& t : m.indices) {
        std::snprintf(buf, sizeof buf, "3 %u %u %u\n", t.x, t.y, t.z);
        s += buf;
    }
    return s;
}

std::string rays_text(const std::vector<Ray>& rays) {
    std::string s = "# test rays\n";
    char buf[256];
    for (const Ray& r : rays) {
        if (std::isinf(r.tmax))
            std::snprintf(buf, sizeof buf, "%.9g %.9g %.9g %.9g %.9g %.9g\n", r.origin.x,
                          r.origin.y, r.origin.z, r.dir.x, r.dir.y, r.dir.z);
        else
            std::snprintf(buf, sizeof buf, "%.9g %.9g %.9g %.9g %.9g %.9g %.9g\n", r.origin.x,
                          r.origin.y, r.origin.z, r.dir.x, r.dir.y, r.dir.z, r.tmax);
        s += buf;
    }
    return s;
}

// What raycast must print for these rays, from brute force over the loaded files.
std::string expected_closest(const TriangleMesh& mesh, const std::vector<Ray>& rays) {
    std::string s;
    char buf[64];
    for (const Ray& r : rays) {
        const Hit h = drtest::brute_closest(mesh, r);
        if (h.found())
            std::snprintf(buf, sizeof buf, "%u %.9g\n", h.prim, h.t);
        else
            std::snprintf(buf, sizeof buf, "-1 inf\n");
        s += buf;
    }
    return s;
}

std::string expected_any(const TriangleMesh& mesh, const std::vector<Ray>& rays) {
    std::string s;
    for (const Ray& r : rays) s += drtest::brute_any(mesh, r) ? "1\n" : "0\n";
    return s;
}

size_t line_count(const std::string& s) {
    return size_t(std::count(s.begin(), s.end(), '\n'));
}

std::vector<Ray> random_rays(const TriangleMesh& mesh, uint32_t n, uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u01(0.f, 1.f);
    const Aabb box = mesh.bounds();
    const float radius = glm::length(box.extent());
    std::vector<Ray> rays;
    for (uint32_t i = 0; i < n; ++i) {
        Ray r;
        r.origin = box.center() + radius * drtest::random_unit(rng);
        const glm::vec3 target = box.min + glm::vec3(u01(rng), u01(rng), u01(rng)) * box.extent();
        r.dir = glm::normalize(target - r.origin);
        if (i % 7 == 3) r.dir.y = (i % 2) ? -0.f : 0.f;  // some axis-parallel components
        if (r.dir == glm::vec3(0)) r.dir = {1, 0, 0};
        if (i % 5 == 2) r.tmax = radius * u01(rng) + 0.01f;  // some finite tmax
        rays.push_back(r);
    }
    return rays;
}

}  // namespace

TEST_CASE("raycast prints '<id> <t>' with %.9g, '-1 inf' for misses, and --any 1/0", "[cli]") {
    drtest::TempDir dir;
    const TriangleMesh box = make_box(2.f, 1.f, 0.5f);
    const std::string mesh = dir.write("box.off", off_text(box));
    // Straight up into the bottom face z = -0.25 at (0.5, 0.125): below the diagonal from vertex 0
    // (-1, -0.5) to vertex 3 (1, 0.5), so triangle 9 = (0, 3, 1), at t = 5 - 0.25. Then a miss
    // beside the box, and the first ray again with tmax short of the face.
    const std::string rays = dir.write("r.rays",
                                       "0.5 0.125 -5 0 0 1\n"
                                       "# a comment\n"
                                       "5 5 5 1 0 0\n"
                                       "0.5 0.125 -5 0 0 1 1\n"
                                       "0.1 0.1 0.1 0.3 0.3 0.3\n");
    const Run r = run_cli(dir, "raycast " + q(mesh) + " --rays " + q(rays) + " -q");
    CHECK(r.code == 0);
    CHECK(r.err.empty());
    // The last ray starts inside the box and leaves through a face at x = 1, y = 0.5 or
    // z = 0.25: z is nearest (t = 0.15 / 0.3 = 0.5).
    const Hit inside = drtest::brute_closest(load_mesh(mesh), load_rays(rays)[3]);
    REQUIRE(inside.found());
    CHECK(inside.t == Approx(0.5f));
    char last[64];
    std::snprintf(last, sizeof last, "%u %.9g\n", inside.prim, inside.t);
    CHECK(r.out == "9 4.75\n-1 inf\n-1 inf\n" + std::string(last));

    const Run any = run_cli(dir, "raycast " + q(mesh) + " --rays " + q(rays) + " --any -q");
    CHECK(any.code == 0);
    CHECK(any.out == "1\n0\n0\n1\n");

    // Without -q, one timing line on stderr and the same stdout.
    const Run loud = run_cli(dir, "raycast " + q(mesh) + " --rays " + q(rays));
    CHECK(loud.code == 0);
    CHECK(loud.out == r.out);
    CHECK(line_count(loud.err) == 1);
}

TEST_CASE("raycast output equals in-process brute force for every builder and leaf size", "[cli]") {
    drtest::TempDir dir;
    TriangleMesh torus = make_torus(1.f, 0.35f, 40, 20);
    const std::string mesh_path = dir.write("torus.off", off_text(torus));
    const std::string rays_path = dir.write("t.rays", rays_text(random_rays(torus, 1500, 5)));
    // The oracle reads the very files the binary reads.
    const TriangleMesh mesh = load_mesh(mesh_path);
    const std::vector<Ray> rays = load_rays(rays_path);
    REQUIRE(rays.size() == 1500);
    const std::string closest = expected_closest(mesh, rays), any = expected_any(mesh, rays);
    // Not a trivial ray set.
    const size_t misses = size_t(std::count(any.begin(), any.end(), '0'));
    CHECK(misses > 100);
    CHECK(misses < 1400);
    const std::vector<std::string> flag_sets = {"", "--builder midpoint --leaf-size 1",
                                                "--builder sah --leaf-size 1 --bins 2",
                                                "--builder midpoint --leaf-size 255 --bins 256"};
    // The renderer's trace tree (the default walk) and the binary tree print the same lines.
    for (const std::string walk : {"wide", "binary"})
        for (size_t k = 0; k < flag_sets.size(); ++k) {
            const std::string flags = flag_sets[k] + " --walk " + walk;
            INFO("flags: " << flags);
            const Run c = run_cli(
                dir, "raycast " + q(mesh_path) + " --rays " + q(rays_path) + " -q " + flags);
            CHECK(c.code == 0);
            CHECK(c.err.empty());
            CHECK(c.out == closest);
            if (k >= 2) continue;  // any-hit for some of them (each run starts a process)
            const Run a = run_cli(
                dir, "raycast " + q(mesh_path) + " --rays " + q(rays_path) + " -q --any " + flags);
            CHECK(a.code == 0);
            CHECK(a.out == any);
        }
}

TEST_CASE("raycast --build-on a deformed copy prints what a tree built on MESH prints", "[cli]") {
    drtest::TempDir dir;
    TriangleMesh m = make_icosphere(3);
    const std::string rest_path = dir.write("rest.off", off_text(m));
    for (size_t i = 0; i < m.current.size(); ++i) {
        const glm::vec3 p = m.rest[i];
        m.current[i] = p * (1.f + 0.4f * std::sin(5.f * p.y)) + glm::vec3(0.3f * p.y, 0, 0);
    }
    const std::string bent_path = dir.write("bent.off", off_text(m));
    const std::string rays_path = dir.write("i.rays", rays_text(random_rays(m, 1000, 9)));
    const std::vector<Ray> rays = load_rays(rays_path);
    for (const std::string flags :
         {"--builder sah", "--builder midpoint --leaf-size 1", "--builder sah --walk binary"}) {
        INFO("flags: " << flags);
        for (const auto& [mesh, other] :
             {std::pair{bent_path, rest_path}, std::pair{rest_path, bent_path}}) {
            INFO("MESH " << mesh << ", --build-on " << other);
            // Each run starts a process: the reverse direction with one builder only.
            if (mesh == rest_path && flags != "--builder sah") continue;
            const Run direct =
                run_cli(dir, "raycast " + q(mesh) + " --rays " + q(rays_path) + " -q " + flags);
            const Run refit = run_cli(dir, "raycast " + q(mesh) + " --rays " + q(rays_path) +
                                               " --build-on " + q(other) + " -q " + flags);
            CHECK(direct.code == 0);
            CHECK(refit.code == 0);
            CHECK(refit.out == direct.out);
            CHECK(refit.out == expected_closest(load_mesh(mesh), rays));
            CHECK(line_count(refit.out) == rays.size());
        }
    }
}

TEST_CASE("raycast: bad input is exit status 2 with one line naming the problem", "[cli]") {
    drtest::TempDir dir;
    const TriangleMesh torus = make_torus(1.f, 0.3f, 8, 6);
    const std::string mesh = dir.write("t.off", off_text(torus));
    const std::string rays = dir.write("ok.rays", "0 0 -5 0 0 1\n");
    auto expect_error = [&](const std::string& args, const std::string& needle) {
        INFO("deformray " << args);
        const Run r = run_cli(dir, args);
        INFO("stderr: " << r.err);
        CHECK(r.code == 2);
        CHECK(r.out.empty());
        CHECK(line_count(r.err) == 1);
        CHECK_THAT(r.err, Catch::Contains(needle));
    };
    SECTION("--build-on a mesh of different topology") {
        const std::string other = dir.write("box.off", off_text(make_box(1, 1, 1)));
        expect_error("raycast " + q(mesh) + " --rays " + q(rays) + " --build-on " + q(other),
                     other);
        // Same vertex count and face count, faces permuted: still a different topology.
        TriangleMesh swapped = torus;
        std::swap(swapped.indices[0], swapped.indices[1]);
        const std::string perm = dir.write("perm.off", off_text(swapped));
        expect_error("raycast " + q(mesh) + " --rays " + q(rays) + " --build-on " + q(perm), perm);
    }
    SECTION("a malformed rays line names its line number") {
        const std::string bad = dir.write("bad.rays", "0 0 -5 0 0 1\n# ok\n\n1 2 3 oops 5 6\n");
        expect_error("raycast " + q(mesh) + " --rays " + q(bad), bad + ":4");
    }
    SECTION("a missing mesh, a missing rays file, a missing --build-on") {
        expect_error("raycast " + q(dir.file("missing.off")) + " --rays " + q(rays),
                     dir.file("missing.off"));
        expect_error("raycast " + q(mesh) + " --rays " + q(dir.file("missing.rays")),
                     dir.file("missing.rays"));
        expect_error(
            "raycast " + q(mesh) + " --rays " + q(rays) + " --build-on " + q(dir.file("gone.off")),
            dir.file("gone.off"));
    }
    SECTION("a mesh file that is not a mesh") {
        const std::string junk = dir.write("junk.off", "hello\n");
        expect_error("raycast " + q(junk) + " --rays " + q(rays), junk);
    }
    SECTION("control characters in a name or a flag are escaped in the line") {
        // A missing mesh whose name would set the terminal's colour, and a flag value with one.
        const std::string gone = dir.file("gone\x1b[31m.off");
        expect_error("raycast " + q(gone) + " --rays " + q(rays), dir.file("gone\\x1b[31m.off"));
        expect_error("raycast " + q(mesh) + " --rays " + q(rays) + " --builder 'sah\x1b[2J'",
                     "sah\\x1b[2J");
        for (const std::string& args :
             {"raycast " + q(gone) + " --rays " + q(rays),
              "raycast " + q(mesh) + " --rays " + q(rays) + " --builder 'x\x1b\ry'"}) {
            const Run r = run_cli(dir, args);
            CHECK(r.code == 2);
            CHECK(r.err.find('\x1b') == std::string::npos);
            CHECK(r.err.find('\r') == std::string::npos);
        }
    }
    SECTION("flags") {
        expect_error("raycast " + q(mesh) + " --rays " + q(rays) + " --no-such-flag", "");
        expect_error("raycast " + q(mesh) + " --rays " + q(rays) + " --builder foo", "foo");
        expect_error("raycast " + q(mesh) + " --rays " + q(rays) + " --leaf-size 0", "leaf");
        expect_error("raycast " + q(mesh) + " --rays " + q(rays) + " --bins 1", "bins");
        expect_error("raycast " + q(mesh) + " --rays " + q(rays) + " --leaf-size x", "");
        expect_error("raycast " + q(mesh), "");  // --rays is required
    }
}

TEST_CASE("rays and info subcommands", "[cli]") {
    drtest::TempDir dir;
    const TriangleMesh torus = make_torus(1.f, 0.3f, 20, 10);
    const std::string mesh = dir.write("t.off", off_text(torus));
    const std::string out = dir.file("gen.rays");
    const Run g = run_cli(dir, "rays " + q(mesh) + " -o " + q(out) + " -n 250 --seed 3");
    CHECK(g.code == 0);
    const std::vector<Ray> rays = load_rays(out);
    CHECK(rays.size() == 250);
    // The generated rays come from outside the mesh's box and most of them hit.
    size_t hits = 0;
    const TriangleMesh loaded = load_mesh(mesh);
    for (const Ray& r : rays) {
        CHECK_FALSE(loaded.bounds().contains(r.origin));
        hits += drtest::brute_any(loaded, r);
    }
    CHECK(hits > 100);
    const Run info = run_cli(dir, "info " + q(mesh) + " --builder midpoint --leaf-size 2");
    CHECK(info.code == 0);
    CHECK_THAT(info.out, Catch::Contains("triangles   400"));
    CHECK_THAT(info.out, Catch::Contains("vertices    200"));
    CHECK_THAT(info.out, Catch::Contains("midpoint, leaf size 2"));
    const Run bad = run_cli(dir, "info " + q(dir.file("none.off")));
    CHECK(bad.code == 2);
    CHECK(line_count(bad.err) == 1);
}
