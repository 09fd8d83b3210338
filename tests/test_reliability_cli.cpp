// Reliability through the real binary: every class of bad input (mesh files, sequence files,
// flags, rays files) exits 2 with one line naming the file and what is wrong and writes nothing
// (each mesh case is also loaded in-process, which is cheaper than a process start, so only a
// representative of each class pays for one);
// a full disk exits 4 leaving nothing half-written; SIGINT and SIGTERM end a render between
// frames with 130 / 143, flushed stats and no partial files, and --resume then finishes the
// sequence with the bytes of an uninterrupted render.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>

#include <catch2/catch.hpp>
#include <thread>

#include "io/mesh_io.h"
#include "render_support.h"

using namespace drtest;

namespace {

std::string le32(uint32_t v) {
    return std::string(reinterpret_cast<const char*>(&v), 4);
}
std::string le_floats(std::initializer_list<float> values) {
    std::string s;
    for (float f : values) s.append(reinterpret_cast<const char*>(&f), 4);
    return s;
}

const std::string kPlyHeadAscii =
    "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
    "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
const std::string kPlyHeadBinary =
    "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
    "property float y\nproperty float z\nelement face 1\nproperty list uchar int "
    "vertex_indices\nend_header\n";
const std::string kTriangleFloats = le_floats({0, 0, 0, 1, 0, 0, 0, 1, 0});
const std::string kBinaryFace = std::string(1, '\3') + le32(0) + le32(1) + le32(2);

std::string binary_stl(uint32_t count, const std::string& triangles) {
    return std::string(80, ' ') + le32(count) + triangles;
}
std::string stl_triangle(float x1) {
    return le_floats({0, 0, 1, 0, 0, 0, x1, 0, 0, 0, 1, 0}) + std::string(2, '\0');
}

// Bytes from a fixed-seed generator: the same "garbage" every run.
std::string garbage(size_t n) {
    std::mt19937 rng(7);
    std::string s(n, '\0');
    for (char& c : s) c = char(rng() & 0xff);
    return s;
}

struct BadFile {
    std::string what, name, content;
    bool through_binary = true;  // false: in-process only, to keep process starts few
};

// One clear line that names `path`, exit 2, nothing on stdout.
void expect_input_error(const CliResult& r, const std::string& path) {
    INFO("stderr: " << r.err);
    CHECK(r.code == 2);
    CHECK(r.out.empty());
    CHECK(count_lines(r.err) == 1);
    CHECK_THAT(r.err, Catch::StartsWith("deformray: ") && Catch::Contains(path));
}

std::string small_sequence(const std::string& pattern, int frames, int samples = 1) {
    return animated_sequence("pattern = \"" + pattern + "\"\nwidth = 40\nheight = 30\nsamples = " +
                                 std::to_string(samples),
                             frames);
}

}  // namespace

TEST_CASE("every bad mesh file exits 2 with one line naming it", "[reliability]") {
    TempDir d;
    const std::string ok_off = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
    const std::vector<BadFile> cases = {
        {"truncated OFF", "cut.off", ok_off.substr(0, ok_off.size() - 8)},
        {"truncated binary PLY, in the vertices", "cut.ply",
         kPlyHeadBinary + kTriangleFloats.substr(0, 20)},
        {"truncated binary PLY, in the faces", "cutface.ply",
         kPlyHeadBinary + kTriangleFloats + kBinaryFace.substr(0, 6), false},
        {"truncated binary STL", "cut.stl", binary_stl(5, stl_triangle(1))},
        {"truncated ASCII STL", "cut_ascii.stl",
         "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0", false},
        {"binary garbage as OFF", "junk.off", garbage(4096), false},
        {"binary garbage as OBJ", "junk.obj", garbage(4096), false},
        {"binary garbage as PLY", "junk.ply", garbage(4096)},
        {"binary garbage as STL", "junk.stl", garbage(4096), false},
        {"PLY with fewer vertices than its header", "count.ply",
         "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
         "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
         "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"},
        {"OFF with fewer faces than its header", "count.off",
         "OFF\n3 4 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", false},
        {"NaN in an ASCII PLY", "nan.ply", kPlyHeadAscii + "0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n"},
        {"NaN in a binary PLY", "nan_bin.ply",
         kPlyHeadBinary + le_floats({0, 0, 0, 1, NAN, 0, 0, 1, 0}) + kBinaryFace, false},
        {"Inf in an ASCII PLY", "inf.ply", kPlyHeadAscii + "0 0 0\n1 inf 0\n0 1 0\n3 0 1 2\n",
         false},
        {"Inf in an OFF", "inf.off", "OFF\n3 1 0\n0 0 0\n1 inf 0\n0 1 0\n3 0 1 2\n"},
        {"a coordinate past float range in an OFF", "huge.off",
         "OFF\n3 1 0\n0 0 0\n1 1e39 0\n0 1 0\n3 0 1 2\n", false},
        {"Inf in an OBJ", "inf.obj", "v 0 0 0\nv 1 -inf 0\nv 0 1 0\nf 1 2 3\n", false},
        {"Inf in a binary STL", "inf.stl", binary_stl(1, stl_triangle(INFINITY))},
        {"NaN in an ASCII STL", "nan.stl",
         "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n"
         "vertex 1 nan 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n"},
        {"index out of range in an OFF", "idx.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n",
         false},
        {"index out of range in an OBJ", "idx.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n"},
        {"index out of range in an ASCII PLY", "idx.ply",
         kPlyHeadAscii + "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", false},
        {"index out of range in a binary PLY", "idx_bin.ply",
         kPlyHeadBinary + kTriangleFloats + std::string(1, '\3') + le32(0) + le32(1) + le32(99)},
        {"an empty file", "empty.off", ""},
    };
    for (const BadFile& c : cases) {
        INFO(c.what);
        const std::string path = d.write(c.name, c.content);
        try {
            dr::load_mesh(path);
            FAIL("loaded without an error");
        } catch (const dr::InputError& e) {
            CHECK_THAT(e.what(), Catch::StartsWith(path));
        }
        if (c.through_binary) expect_input_error(run_deformray(d, "info " + sq(path)), path);
    }
    SECTION("a directory, a pipe, a missing file") {
        fs::create_directories(d.path() / "dir.off");
        expect_input_error(run_deformray(d, "info " + sq(d.file("dir.off"))), d.file("dir.off"));
        REQUIRE(::mkfifo(d.file("pipe.off").c_str(), 0600) == 0);
        expect_input_error(run_deformray(d, "info " + sq(d.file("pipe.off"))), d.file("pipe.off"));
        expect_input_error(run_deformray(d, "info " + sq(d.file("gone.off"))), d.file("gone.off"));
    }
}

TEST_CASE("every bad rays file exits 2 with one line naming it", "[reliability]") {
    TempDir d;
    const std::string mesh = d.write("tri.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
    const std::vector<BadFile> cases = {
        {"a word for a number", "word.rays", "0 0 -5 0 0 one\n"},
        {"too few numbers", "few.rays", "0 0 -5 0 0\n"},
        {"NaN in the origin", "nan.rays", "0 nan -5 0 0 1\n"},
        {"a zero direction", "zero.rays", "0 0 -5 0 0 0\n"},
        {"binary garbage", "junk.rays", garbage(2048)},
        {"an empty file", "empty.rays", ""},
    };
    for (const BadFile& c : cases) {
        INFO(c.what);
        const std::string path = d.write(c.name, c.content);
        expect_input_error(run_deformray(d, "raycast " + sq(mesh) + " --rays " + sq(path)), path);
    }
    fs::create_directories(d.path() / "dir.rays");
    expect_input_error(
        run_deformray(d, "raycast " + sq(mesh) + " --rays " + sq(d.file("dir.rays"))),
        d.file("dir.rays"));
}

TEST_CASE("bad sequence files and mesh files they name exit 2 with one line", "[reliability]") {
    TempDir d;
    const std::string head =
        "frames = { count = 2 }\noutput = { pattern = \"out/f.####.png\", "
        "width = 8, height = 6 }\n";
    const std::string bad_mesh = d.write("nan.obj", "v 0 0 0\nv nan 1 0\nv 0 1 0\nf 1 2 3\n");
    const std::vector<BadFile> cases = {
        {"binary garbage", "junk.toml", garbage(1024)},
        {"an empty file", "empty.toml", ""},
        {"a mesh file with NaN", "nanmesh.toml",
         head + "[[meshes]]\nname = \"m\"\nfile = \"nan.obj\"\n"},
        {"a mesh file that is a directory", "dirmesh.toml",
         head + "[[meshes]]\nname = \"m\"\nfile = \"sub.off\"\n"},
        {"a mesh file name longer than the OS allows", "longname.toml",
         head + "[[meshes]]\nname = \"m\"\nfile = \"" + std::string(300, 'u') + ".off\"\n"},
        {"an out-of-range integer", "range.toml",
         "frames = { count = 99999999999999 }\n[[meshes]]\nname = \"m\"\nbox = [1, 1, 1]\n"},
    };
    fs::create_directories(d.path() / "sub.off");
    for (const BadFile& c : cases) {
        INFO(c.what);
        const std::string path = d.write(c.name, c.content);
        expect_input_error(run_deformray(d, "render -q " + sq(path)), path);
        CHECK(list_dir(d.path() / "out").empty());
    }
    const CliResult r = run_deformray(d, "render -q " + sq(d.file("nanmesh.toml")));
    CHECK_THAT(r.err, Catch::Contains(bad_mesh + ":2:") && Catch::Contains("meshes[0].file"));
}

TEST_CASE("bad flags exit 2 with one line naming the flag", "[reliability]") {
    TempDir d;
    const std::string seq = d.write("s.toml", small_sequence("out/f.####.png", 4));
    const std::vector<std::pair<std::string, std::string>> cases = {
        {"render --no-such-flag", "--no-such-flag"}, {"render --resolution 12", "--resolution"},
        {"render --samples x", "--samples"},         {"render --threads 0", "--threads"},
        {"render --frames a:b", "--frames"},         {"render --frames -1:2", "--frames"},
        {"render --policy every:0", "every:0"},      {"render --stats s.txt", "--stats"},
        {"sweep --policies refit,bogus", "bogus"},
    };
    for (const auto& [command, mention] : cases) {
        const std::string verb = command.substr(0, command.find(' '));
        const std::string flags = command.substr(verb.size());
        INFO(command);
        const CliResult r = run_deformray(d, verb + " " + sq(seq) + " -q" + flags);
        CHECK(r.code == 2);
        CHECK(count_lines(r.err) == 1);
        CHECK_THAT(r.err, Catch::Contains(mention));
        CHECK(list_dir(d.path() / "out").empty());
    }
}

TEST_CASE("an unwritable or full output directory fails at the first frame, leaving nothing",
          "[reliability]") {
    TempDir d;
    const std::string seq = d.write("s.toml", small_sequence("out/f.####.png", 3, 4));
    SECTION("a directory that cannot be created: exit 2 before any frame") {
        d.write("file", "not a directory");
        const CliResult r =
            run_deformray(d, "render -q " + sq(seq) + " -o " + sq(d.file("file/f.####.png")));
        CHECK(r.code == 2);
        CHECK(count_lines(r.err) == 1);
        CHECK_THAT(r.err, Catch::Contains(d.file("file")));
    }
    SECTION("an output name longer than the OS allows: exit 2 before any frame") {
        const std::string pattern = d.file(std::string(300, 'o') + "/f.####.png");
        const CliResult r = run_deformray(d, "render -q " + sq(seq) + " -o " + sq(pattern));
        CHECK(r.code == 2);
        CHECK(count_lines(r.err) == 1);
        CHECK_THAT(r.err, Catch::Contains(std::string(300, 'o')));
    }
    SECTION("a full disk (a file size limit): exit 4 naming the frame, no file left") {
        // `ulimit -f` caps every file this process writes at 1 kB (two 512-byte blocks), far
        // below one frame; the write fails with EFBIG as it would with ENOSPC, and ignoring
        // SIGXFSZ makes it an error return rather than a kill.
        const CliResult r =
            run_deformray(d, "render -q " + sq(seq) + " --stats " + sq(d.file("stats.csv")), "",
                          "trap '' XFSZ; ulimit -f 2");
        INFO("stderr: " << r.err);
        CHECK(r.code == 4);
        CHECK(count_lines(r.err) == 1);
        CHECK_THAT(r.err, Catch::Contains(d.file("out/f.0000.png")));
        CHECK(list_dir(d.path() / "out").empty());
        // The stats file holds its header and no row: no frame was finished.
        CHECK(count_lines(read_text(d.file("stats.csv"))) == 1);
    }
}

namespace {

// A render started in the background, with stderr captured: the test signals it mid-run.
class BackgroundRender {
  public:
    BackgroundRender(const TempDir& d, const std::vector<std::string>& args)
        : err_(d.file(".render-err")) {
        std::vector<std::string> argv_text = {DEFORMRAY_BIN};
        argv_text.insert(argv_text.end(), args.begin(), args.end());
        std::vector<char*> argv;
        for (std::string& a : argv_text) argv.push_back(a.data());
        argv.push_back(nullptr);
        posix_spawn_file_actions_t files;
        posix_spawn_file_actions_init(&files);
        posix_spawn_file_actions_addopen(&files, 2, err_.c_str(), O_WRONLY | O_CREAT | O_TRUNC,
                                         0644);
        REQUIRE(posix_spawn(&pid_, DEFORMRAY_BIN, &files, nullptr, argv.data(), environ) == 0);
        posix_spawn_file_actions_destroy(&files);
    }
    ~BackgroundRender() {
        if (pid_ > 0) ::kill(pid_, SIGKILL), wait();
    }
    pid_t pid() const { return pid_; }
    // The exit status, or -1 if it did not exit normally.
    int wait() {
        int status = 0;
        ::waitpid(pid_, &status, 0);
        pid_ = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    }
    std::string err() const { return read_text(err_); }

  private:
    std::string err_;
    pid_t pid_ = -1;
};

}  // namespace

TEST_CASE("SIGINT and SIGTERM stop a render between frames, and --resume finishes it identically",
          "[reliability]") {
    constexpr int kFrames = 120;
    TempDir d;
    const std::string seq = d.write("s.toml", small_sequence("out/f.####.png", kFrames, 2));
    REQUIRE(
        run_deformray(d, "render -q " + sq(seq) + " -o " + sq(d.file("whole/f.####.png"))).code ==
        0);
    const std::vector<std::string> whole = list_dir(d.path() / "whole");
    REQUIRE(whole.size() == size_t(kFrames));
    for (const auto& [signal, status] : {std::pair{SIGINT, 130}, std::pair{SIGTERM, 143}}) {
        INFO("signal " << signal);
        const fs::path out = d.path() / "out";
        fs::remove_all(out);
        const std::string stats = d.file("stats.csv");
        BackgroundRender run(d, {"render", seq, "-q", "--stats", stats});
        // Signal once the second frame is on disk: well inside the run.
        const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
        while (!fs::exists(out / "f.0001.png") && std::chrono::steady_clock::now() < deadline)
            std::this_thread::sleep_for(std::chrono::milliseconds(2));
        REQUIRE(::kill(run.pid(), signal) == 0);
        CHECK(run.wait() == status);
        INFO("stderr: " << run.err());
        CHECK(count_lines(run.err()) == 1);
        CHECK_THAT(run.err(), Catch::Contains("interrupted") && Catch::Contains("--resume"));

        // Only whole frames, numbered from 0 without a gap, and no temporary files.
        const std::vector<std::string> done = list_dir(out);
        REQUIRE(done.size() >= 2);
        CHECK(done.size() < size_t(kFrames));
        CHECK(done == std::vector<std::string>(whole.begin(), whole.begin() + done.size()));
        for (const std::string& name : done)
            CHECK(read_text((out / name).string()) == read_text(d.file("whole/" + name)));
        // The stats hold exactly the finished frames: a header and one row each.
        const std::string rows = read_text(stats);
        CHECK(count_lines(rows) == 1 + int(done.size()));

        const CliResult resumed = run_deformray(d, "render -q --resume " + sq(seq));
        CHECK(resumed.code == 0);
        CHECK(list_dir(out) == whole);
        for (const std::string& name : whole) {
            INFO(name);
            CHECK(read_text((out / name).string()) == read_text(d.file("whole/" + name)));
        }
    }
}
