// Movies: `render --movie` and `movie` run ffmpeg on the frames; the files they make are read back
// with ffprobe, an independent decoder, and compared with the sequence (frames, size, rate).
// Fake ffmpeg programs (shell scripts) fail or hang on purpose, to check that no partial movie and
// no temporary file is ever left.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>

#include <cstdio>
#include <map>
#include <thread>

#include "io/frame_pattern.h"
#include "render_support.h"

extern char** environ;

using namespace drtest;

namespace {

constexpr int kFrames = 5;

// A directory with a space and a quote, so that no path reaches a shell or ffmpeg unquoted.
const char* const kAwkwardDir = "out dir's";

std::string tiny_sequence(const std::string& pattern, int width, int height) {
    return animated_sequence("pattern = \"" + pattern + "\"\nwidth = " + std::to_string(width) +
                                 "\nheight = " + std::to_string(height),
                             kFrames);
}

bool have_ffprobe() {
    return std::system("command -v ffprobe >/dev/null 2>&1") == 0;
}

// What ffprobe says of the movie's first video stream, decoding every frame to count them.
std::map<std::string, std::string> probe(const TempDir& d, const std::string& movie) {
    const std::string out = d.file(".probe");
    const std::string cmd =
        "ffprobe -v error -count_frames -select_streams v:0 -show_entries "
        "stream=width,height,nb_read_frames,r_frame_rate -of default=noprint_wrappers=1 " +
        sq(movie) + " >" + sq(out) + " 2>&1";
    std::map<std::string, std::string> fields;
    if (std::system(cmd.c_str()) != 0) return fields;
    std::istringstream lines(read_text(out));
    for (std::string line; std::getline(lines, line);) {
        const size_t eq = line.find('=');
        if (eq != std::string::npos) fields[line.substr(0, eq)] = line.substr(eq + 1);
    }
    return fields;
}

void expect_movie(const TempDir& d, const std::string& movie, int frames, int width, int height,
                  const std::string& rate) {
    INFO("movie " << movie);
    auto f = probe(d, movie);
    CHECK(f["nb_read_frames"] == std::to_string(frames));
    CHECK(f["width"] == std::to_string(width));
    CHECK(f["height"] == std::to_string(height));
    if (!rate.empty()) CHECK(f["r_frame_rate"] == rate);
}

// Hidden files in a directory: temporary files of writers that did not finish.
std::vector<std::string> hidden_files(const fs::path& dir) {
    std::vector<std::string> hidden;
    for (const std::string& name : list_dir(dir))
        if (name[0] == '.') hidden.push_back(name);
    return hidden;
}

// A stand-in for ffmpeg: it lists the encoders a movie needs, then runs `body` with $out the
// file ffmpeg would write (its last argument, without the "file:" prefix).
std::string fake_ffmpeg(const TempDir& d, const std::string& name, const std::string& body) {
    const std::string path = d.write(name,
                                     "#!/bin/sh\n"
                                     "case \"$*\" in *-encoders*)\n"
                                     "  echo ' V....D libx264     H.264'\n"
                                     "  echo ' V....D libvpx-vp9  VP9'\n"
                                     "  echo ' V....D gif         GIF'\n"
                                     "  exit 0;;\n"
                                     "esac\n"
                                     "for last; do :; done\n"
                                     "out=\"${last#file:}\"\n" +
                                         body);
    fs::permissions(path, fs::perms::owner_all);
    return path;
}

std::string with_ffmpeg(const std::string& program) {
    return "export DEFORMRAY_FFMPEG=" + sq(program);
}

void expect_one_line(const CliResult& r, int code, const std::string& part) {
    INFO("stderr: " << r.err);
    CHECK(r.code == code);
    CHECK(count_lines(r.err) == 1);
    CHECK_THAT(r.err, Catch::StartsWith("deformray: ") && Catch::Contains(part));
}

}  // namespace

TEST_CASE("printf_spelling reads back, through printf, as the pattern's own paths", "[movie]") {
    for (const std::string spelling :
         {"out/f.####.png", "a#b/f_%04d.exr", "f%d.png", "x/#.100%.tif", "frame.#######.jpg"}) {
        const dr::FramePattern pattern(spelling);
        INFO(spelling << " as " << pattern.printf_spelling());
        for (int frame : {0, 7, 42, 12345, 99999999}) {
            char buf[256];
            std::snprintf(buf, sizeof buf, pattern.printf_spelling().c_str(), frame);
            CHECK(std::string(buf) == pattern.path(frame));
        }
    }
}

TEST_CASE("render --movie encodes the finished frames; ffprobe reads back the sequence",
          "[movie]") {
    if (!have_ffprobe()) {
        WARN("ffprobe is not installed (tools/setup.sh installs it): movie contents not checked");
        return;
    }
    TempDir d;
    const fs::path dir = d.path() / kAwkwardDir;
    const std::string seq = d.write("s.toml", tiny_sequence("out/f.####.png", 40, 30));
    const std::string movie = (dir / "m'1.mp4").string();
    const CliResult r =
        run_deformray(d, "render -q " + sq(seq) + " -o " + sq((dir / "f.####.png").string()) +
                             " --movie " + sq(movie));
    INFO("stderr: " << r.err);
    REQUIRE(r.code == 0);
    CHECK(r.err.empty());
    // The sequence's fps is 12.
    expect_movie(d, movie, kFrames, 40, 30, "12/1");
    CHECK(hidden_files(dir).empty());

    SECTION("movie encodes the frames on disk, as gif and webm, and a frame range") {
        for (const std::string name : {"m.gif", "m.webm"}) {
            const std::string out = (dir / name).string();
            const CliResult m =
                run_deformray(d, "movie -q " + sq(seq) + " -i " +
                                     sq((dir / "f.####.png").string()) + " -o " + sq(out));
            INFO("stderr: " << m.err);
            CHECK(m.code == 0);
            expect_movie(d, out, kFrames, 40, 30, name == "m.webm" ? "12/1" : "");
        }
        const std::string part = (dir / "part.mp4").string();
        const CliResult m = run_deformray(d, "movie -q " + sq(seq) + " --frames 1:3 -i " +
                                                 sq((dir / "f.####.png").string()) + " -o " +
                                                 sq(part) + " --crf 30");
        CHECK(m.code == 0);
        expect_movie(d, part, 3, 40, 30, "12/1");
        CHECK(hidden_files(dir).empty());
    }
    SECTION("an existing movie is kept unless --overwrite replaces it") {
        const std::string frames = sq((dir / "f.####.png").string());
        const auto before = read_text(movie);
        const fs::file_time_type untouched = old_time();
        fs::last_write_time(movie, untouched);
        expect_one_line(run_deformray(d, "movie -q " + sq(seq) + " -i " + frames + " -o " +
                                             sq(movie) + " --frames 0:1"),
                        2, "--overwrite");
        // render checks the movie before any frame: --overwrite would replace the frames too.
        fs::remove_all(dir / "again");
        expect_one_line(
            run_deformray(d, "render -q " + sq(seq) + " -o " +
                                 sq((dir / "again/f.####.png").string()) + " --movie " + sq(movie)),
            2, "--overwrite");
        CHECK(list_dir(dir / "again").empty());
        CHECK(run_deformray(
                  d, "render -q --resume " + sq(seq) + " -o " + frames + " --movie " + sq(movie))
                  .code == 0);
        CHECK(fs::last_write_time(movie) == untouched);
        CHECK(read_text(movie) == before);
        const CliResult replaced =
            run_deformray(d, "movie -q --overwrite " + sq(seq) + " -i " + frames + " -o " +
                                 sq(movie) + " --frames 0:1");
        CHECK(replaced.code == 0);
        expect_movie(d, movie, 2, 40, 30, "12/1");
    }
}

TEST_CASE("an odd frame size is padded by one pixel for H.264 only", "[movie]") {
    if (!have_ffprobe()) {
        WARN("ffprobe is not installed (tools/setup.sh installs it): movie contents not checked");
        return;
    }
    TempDir d;
    const std::string seq = d.write("s.toml", tiny_sequence(d.file("f.####.png"), 40, 30));
    const CliResult r = run_deformray(
        d, "render " + sq(seq) + " --resolution 41x31 --movie " + sq(d.file("odd.mp4")));
    INFO("stderr: " << r.err);
    REQUIRE(r.code == 0);
    CHECK_THAT(r.err, Catch::Contains("41x31") && Catch::Contains("42x32"));
    expect_movie(d, d.file("odd.mp4"), kFrames, 42, 32, "12/1");
    // movie takes the frames' size from the first frame: --resolution need not be repeated.
    REQUIRE(run_deformray(d, "movie -q " + sq(seq) + " -o " + sq(d.file("odd.webm"))).code == 0);
    expect_movie(d, d.file("odd.webm"), kFrames, 41, 31, "12/1");
}

TEST_CASE("movie refuses missing frames, naming them, and writes nothing", "[movie]") {
    TempDir d;
    const std::string seq = d.write("s.toml", tiny_sequence(d.file("out/f.####.png"), 40, 30));
    REQUIRE(run_deformray(d, "render -q " + sq(seq) + " --frames 0:2").code == 0);
    fs::remove(d.file("out/f.0001.png"));
    const CliResult r = run_deformray(d, "movie " + sq(seq) + " -o " + sq(d.file("out/m.mp4")));
    expect_one_line(r, 5, d.file("out/f.0001.png"));
    // Frames 1 and 3 to 4 are missing: named as ranges, and counted.
    CHECK_THAT(r.err, Catch::Contains("1,3:4") && Catch::Contains("3 of 5"));
    CHECK(list_dir(d.path() / "out") == std::vector<std::string>{"f.0000.png", "f.0002.png"});

    // Every frame there, but one of another size than the first.
    REQUIRE(run_deformray(d, "render -q --resume " + sq(seq)).code == 0);
    REQUIRE(
        run_deformray(d, "render -q --overwrite --frames 3 --resolution 20x16 " + sq(seq)).code ==
        0);
    const CliResult sized = run_deformray(d, "movie " + sq(seq) + " -o " + sq(d.file("out/m.mp4")));
    expect_one_line(sized, 5, "not 40x30 3");
    CHECK(!fs::exists(d.file("out/m.mp4")));
}

TEST_CASE("a missing or broken ffmpeg is one line before any frame is rendered", "[movie]") {
    TempDir d;
    const std::string seq = d.write("s.toml", tiny_sequence(d.file("out/f.####.png"), 40, 30));
    const std::string render = "render -q " + sq(seq) + " --movie " + sq(d.file("out/m.mp4"));
    const std::vector<std::pair<std::string, std::string>> cases = {
        {"unset DEFORMRAY_FFMPEG; export PATH=" + sq(d.file("empty")), "apt-get install ffmpeg"},
        {with_ffmpeg(d.file("no-such-ffmpeg")), "apt-get install ffmpeg"},
        {with_ffmpeg("/bin/false"), "/bin/false"},
    };
    for (const auto& [shell, part] : cases) {
        INFO(shell);
        expect_one_line(run_deformray(d, render, "", shell), 2, part);
        CHECK(list_dir(d.path() / "out").empty());
    }
}

TEST_CASE("a failing ffmpeg leaves no movie and no temporary file, and says why", "[movie]") {
    TempDir d;
    const std::string seq = d.write("s.toml", tiny_sequence(d.file("out/f.####.png"), 40, 30));
    const std::string ffmpeg = fake_ffmpeg(d, "ffmpeg-fails",
                                           "printf 'half a movie' > \"$out\"\n"
                                           "echo 'first complaint' >&2\n"
                                           "echo '[libx264 @ 0x1] the encoder broke down' >&2\n"
                                           "exit 1\n");
    const CliResult r = run_deformray(
        d, "render -q " + sq(seq) + " --movie " + sq(d.file("out/m.mp4")), "", with_ffmpeg(ffmpeg));
    expect_one_line(r, 4, "the encoder broke down");
    CHECK_THAT(r.err, Catch::Contains(d.file("out/m.mp4")) && !Catch::Contains("first complaint"));
    // The frames were rendered; the movie alone is missing, and no part of it is left.
    std::vector<std::string> frames;
    for (int f = 0; f < kFrames; ++f) frames.push_back(frame_name("f", f, ".png"));
    CHECK(list_dir(d.path() / "out") == frames);
}

namespace {

// `deformray ARGS` started in the background, in a process group of its own as a shell job is,
// with DEFORMRAY_FFMPEG set to `ffmpeg` and stderr into `err`.
pid_t spawn_job(const std::vector<std::string>& args, const std::string& ffmpeg,
                const std::string& err) {
    std::vector<std::string> argv_text = {DEFORMRAY_BIN};
    argv_text.insert(argv_text.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& a : argv_text) argv.push_back(a.data());
    argv.push_back(nullptr);
    std::vector<std::string> env_text = {"DEFORMRAY_FFMPEG=" + ffmpeg};
    for (char** e = environ; *e; ++e)
        if (std::string(*e).rfind("DEFORMRAY_FFMPEG=", 0) != 0) env_text.push_back(*e);
    std::vector<char*> env;
    for (std::string& e : env_text) env.push_back(e.data());
    env.push_back(nullptr);
    posix_spawn_file_actions_t files;
    posix_spawn_file_actions_init(&files);
    posix_spawn_file_actions_addopen(&files, 2, err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawnattr_t attr;
    posix_spawnattr_init(&attr);
    posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETPGROUP);
    posix_spawnattr_setpgroup(&attr, 0);
    pid_t pid = -1;
    const int error = posix_spawn(&pid, DEFORMRAY_BIN, &files, &attr, argv.data(), env.data());
    posix_spawnattr_destroy(&attr);
    posix_spawn_file_actions_destroy(&files);
    REQUIRE(error == 0);
    return pid;
}

int wait_exit_status(pid_t pid) {
    int status = 0;
    ::waitpid(pid, &status, 0);
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

}  // namespace

TEST_CASE("an interrupted encode leaves no movie and no temporary file", "[movie]") {
    TempDir d;
    const std::string seq = d.write("s.toml", tiny_sequence(d.file("out/f.####.png"), 40, 30));
    REQUIRE(run_deformray(d, "render -q " + sq(seq)).code == 0);
    // Half a movie written, then an encode that goes on: the signal comes in the middle of it.
    const std::string ffmpeg =
        fake_ffmpeg(d, "ffmpeg-hangs", "printf 'half a movie' > \"$out\"\nexec sleep 60\n");
    // SIGINT to deformray alone (kill), and to its process group (Ctrl-C), which ffmpeg is in.
    for (const bool group : {false, true}) {
        INFO((group ? "SIGINT to the process group" : "SIGINT to deformray"));
        const std::string err = d.file(".movie-err");
        const pid_t pid = spawn_job({"movie", seq, "-o", d.file("out/m.mp4")}, ffmpeg, err);
        const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
        while (hidden_files(d.path() / "out").empty() &&
               std::chrono::steady_clock::now() < deadline)
            std::this_thread::sleep_for(std::chrono::milliseconds(5));
        CHECK(hidden_files(d.path() / "out").size() == 1);
        REQUIRE(::kill(group ? -pid : pid, SIGINT) == 0);
        CHECK(wait_exit_status(pid) == 130);
        INFO("stderr: " << read_text(err));
        CHECK_THAT(read_text(err), Catch::Contains("interrupted") && Catch::Contains("no movie"));
        CHECK(count_lines(read_text(err)) == 1);
        CHECK(hidden_files(d.path() / "out").empty());
        CHECK(!fs::exists(d.file("out/m.mp4")));
    }
}
