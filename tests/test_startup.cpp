// Start-up: commands that touch no image never map the image module or OpenImageIO (seen through
// the dynamic loader's own LD_DEBUG=files log), commands that write one do, and a binary whose
// module is missing or broken says so in one line and exits 1 while the rest of it still works.
#include <catch2/catch.hpp>
#include <filesystem>
#include <string>

#include "io/image_io.h"
#include "io/image_module_load.h"
#include "render_support.h"

namespace {

namespace fs = std::filesystem;
using drtest::CliResult;
using drtest::sq;

#ifdef DEFORMRAY_IMAGE_MODULE
// The test binary sits in tests/, not beside the module it calls through (test_soak, the
// render CLI tests' in-process writes).
const bool kModulePathSet = (dr::set_image_module_path(DEFORMRAY_IMAGE_MODULE), true);
#endif

const char* kOneTriangle = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
const char* kOneRay = "0.2 0.2 -1 0 0 1\n";

std::string sequence_file(const drtest::TempDir& d) {
    return d.write("s.toml", drtest::animated_sequence(
                                 "pattern = \"out/f.####.png\"\nwidth = 24\nheight = 16", 2));
}

// Runs `binary ARGS` in `dir` with stdout and stderr captured; `env` prefixes the command.
CliResult run_binary(const drtest::TempDir& d, const std::string& binary, const std::string& args,
                     const std::string& env = "") {
    static int counter = 0;
    const std::string tag = std::to_string(counter++);
    const std::string out = d.file(".out" + tag), err = d.file(".err" + tag);
    const std::string cmd = "cd " + sq(d.path().string()) + " && " + env + " " + sq(binary) + " " +
                            args + " >" + sq(out) + " 2>" + sq(err);
    const int status = std::system(cmd.c_str());
    CliResult r;
    r.code = (status != -1 && WIFEXITED(status)) ? WEXITSTATUS(status) : -1;
    r.out = drtest::read_text(out);
    r.err = drtest::read_text(err);
    return r;
}

// What the dynamic loader logged opening, for `args` run by the test's deformray.
CliResult loader_log(const drtest::TempDir& d, const std::string& args) {
    return run_binary(d, DEFORMRAY_BIN, args, "LD_DEBUG=files");
}

bool mentions(const std::string& log, const std::string& what) {
    return log.find(what) != std::string::npos;
}

}  // namespace

TEST_CASE(
    "image_size reads back the size write_image wrote; a file that is no image is an "
    "InputError naming it",
    "[startup][image]") {
    drtest::TempDir d;
    for (const char* ext : {".png", ".exr", ".bmp"}) {
        INFO(ext);
        dr::Image image;
        image.width = 7;
        image.height = 3;
        image.rgb.assign(size_t(7 * 3 * 3), 0.25f);
        const std::string path = d.file(std::string("f") + ext);
        dr::write_image(image, path);
        const dr::ImageSize size = dr::image_size(path);
        CHECK(size.width == drtest::read_pixels(path).width);
        CHECK(size.height == drtest::read_pixels(path).height);
        CHECK(size.width == 7);
    }
    const std::string text = d.write("t.png", "not an image\n");
    CHECK_THROWS_AS(dr::image_size(text), dr::InputError);
    CHECK_THROWS_WITH(dr::image_size(text), Catch::StartsWith(text + ": cannot read the frame: "));
}

#ifndef DEFORMRAY_LINK_IMAGE_IO

TEST_CASE(
    "commands that touch no image (--help, raycast, rays, info, bake) never load the image "
    "module",
    "[startup]") {
    drtest::TempDir d;
    const std::string mesh = d.write("t.off", kOneTriangle);
    const std::string rays = d.write("r.rays", kOneRay);
    const std::string seq = sequence_file(d);
    const std::string commands[] = {
        "--help",
        "raycast " + sq(mesh) + " --rays " + sq(rays) + " -q",
        "rays " + sq(mesh) + " -n 10 -o " + sq(d.file("gen.rays")),
        "info " + sq(mesh),
        "bake " + sq(seq) + " --mesh blob -o " + sq(d.file("baked/b.####.obj")),
    };
    for (const std::string& args : commands) {
        INFO(args);
        const CliResult r = loader_log(d, args);
        CHECK(r.code == 0);
        // The log is a real one: it shows the libraries the binary does map.
        CHECK(mentions(r.err, "libtbb"));
        CHECK_FALSE(mentions(r.err, dr::kImageModuleFile));
        CHECK_FALSE(mentions(r.err, "libOpenImageIO"));
    }
}

TEST_CASE("render loads the image module and OpenImageIO when it writes a frame", "[startup]") {
    drtest::TempDir d;
    const std::string seq = sequence_file(d);
    const CliResult r = loader_log(d, "render " + sq(seq) + " -q");
    CHECK(r.code == 0);
    CHECK(mentions(r.err, dr::kImageModuleFile));
    CHECK(mentions(r.err, "libOpenImageIO"));
    CHECK(fs::exists(d.path() / "out" / "f.0000.png"));
    CHECK(fs::exists(d.path() / "out" / "f.0001.png"));
}

TEST_CASE(
    "a binary without its image module: one line and exit 1 where it needs images, the "
    "rest works",
    "[startup]") {
    drtest::TempDir d;
    const fs::path bin = d.path() / "bin" / "deformray";
    fs::create_directories(bin.parent_path());
    fs::copy_file(DEFORMRAY_BIN, bin);
    const std::string seq = sequence_file(d);
    const std::string mesh = d.write("t.off", kOneTriangle);
    const std::string rays = d.write("r.rays", kOneRay);

    const CliResult render = run_binary(d, bin.string(), "render " + sq(seq) + " -q");
    CHECK(render.code == 1);
    CHECK(drtest::count_lines(render.err) == 1);
    CHECK_THAT(render.err, Catch::Contains("the image module is missing"));
    CHECK_THAT(render.err, Catch::Contains(std::string("cmake --build build --target ") +
                                           dr::kImageModuleTarget));
    CHECK_FALSE(fs::exists(d.path() / "out" / "f.0000.png"));
    // verify reads frames only when there are some.
    REQUIRE(run_binary(d, DEFORMRAY_BIN, "render " + sq(seq) + " -q").code == 0);
    const CliResult verify = run_binary(d, bin.string(), "verify " + sq(seq) + " --chunks 1");
    CHECK(verify.code == 1);
    CHECK(drtest::count_lines(verify.err) == 1);

    const CliResult help = run_binary(d, bin.string(), "--help");
    CHECK(help.code == 0);
    CHECK_THAT(help.out, Catch::Contains("raycast"));
    const CliResult raycast =
        run_binary(d, bin.string(), "raycast " + sq(mesh) + " --rays " + sq(rays) + " -q");
    CHECK(raycast.code == 0);
    CHECK(raycast.out == "0 1\n");

    // A file of that name that is no shared object.
    d.write("bin/" + std::string(dr::kImageModuleFile), "not an ELF file\n");
    const CliResult broken = run_binary(d, bin.string(), "render " + sq(seq) + " -q");
    CHECK(broken.code == 1);
    CHECK(drtest::count_lines(broken.err) == 1);
    CHECK_THAT(broken.err, Catch::Contains("cannot load the image module"));
    CHECK_THAT(broken.err, Catch::Contains("--target"));
}

TEST_CASE("an installed tree finds its module in ../lib/deformray", "[startup]") {
    drtest::TempDir d;
    const fs::path bin = d.path() / "bin" / "deformray";
    const fs::path module = d.path() / "lib" / "deformray" / dr::kImageModuleFile;
    fs::create_directories(bin.parent_path());
    fs::create_directories(module.parent_path());
    fs::copy_file(DEFORMRAY_BIN, bin);
    fs::copy_file(fs::path(DEFORMRAY_BIN).parent_path() / dr::kImageModuleFile, module);
    const CliResult r = run_binary(d, bin.string(), "render " + sequence_file(d) + " -q");
    CHECK(r.code == 0);
    CHECK(r.err.empty());
    CHECK(drtest::read_pixels((d.path() / "out" / "f.0001.png").string()).ok);
}

#else

TEST_CASE("a binary with image I/O linked in renders without any module beside it", "[startup]") {
    drtest::TempDir d;
    const fs::path bin = d.path() / "deformray";
    fs::copy_file(DEFORMRAY_BIN, bin);
    const CliResult r = run_binary(d, bin.string(), "render " + sequence_file(d) + " -q");
    CHECK(r.code == 0);
    CHECK(drtest::read_pixels((d.path() / "out" / "f.0001.png").string()).ok);
}

#endif
