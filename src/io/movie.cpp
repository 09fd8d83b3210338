#include "io/movie.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <stdio.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <vector>

#include "geom/mesh.h"
#include "io/file_checks.h"
#include "io/frame_pattern.h"
#include "io/image_io.h"

extern char** environ;

namespace dr {

namespace {

namespace fs = std::filesystem;

const char* const kInstall = "install it with `apt-get install ffmpeg` (or run tools/setup.sh)";

// ffmpeg's output kept for the error message: its tail is where the reason is.
constexpr size_t kKeptOutput = 64 * 1024;

// How often a running ffmpeg is checked for an interrupt, in milliseconds.
constexpr int kPollMs = 100;

const char* encoder_of(MovieFormat f) {
    switch (f) {
        case MovieFormat::mp4:
            return "libx264";
        case MovieFormat::webm:
            return "libvpx-vp9";
        case MovieFormat::gif:
            return "gif";
    }
    return "";
}

// The same name image_io gives a frame's temporary file, so partial_files() finds a killed
// encoder's leftovers as it finds a killed frame writer's.
fs::path temp_beside(const fs::path& target) {
    return target.parent_path() / ("." + target.stem().string() + ".partial-" +
                                   std::to_string(::getpid()) + target.extension().string());
}

// ffmpeg reads "name:" at the start of a path as a protocol; "file:" with an absolute path
// keeps every path a plain file, whatever its first directory is called.
std::string ffmpeg_file(const fs::path& path) {
    return "file:" + fs::absolute(path).lexically_normal().string();
}

std::string decimal(double v) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.17g", v);
    return buf;
}

bool is_executable_file(const std::string& path) {
    const PathLookup l = look_up(path);
    return l.problem.empty() && fs::is_regular_file(l.status) && ::access(path.c_str(), X_OK) == 0;
}

// The last line ffmpeg wrote that says something ("Conversion failed!" says only that it did).
std::string last_error_line(const std::string& output) {
    size_t end = output.size();
    while (end > 0) {
        const size_t start = output.find_last_of("\r\n", end - 1);
        const size_t from = start == std::string::npos ? 0 : start + 1;
        std::string line = output.substr(from, end - from);
        while (!line.empty() && line.back() == ' ') line.pop_back();
        if (!line.empty() && line != "Conversion failed!") return line;
        if (start == std::string::npos) break;
        end = start;
    }
    return "";
}

struct ChildRun {
    int status = -1;  // the exit status, or -1 when a signal ended it
    int signal = 0;
    bool stopped = false;
    std::string output;  // stdout and stderr, the last kKeptOutput bytes
};

void keep_tail(std::string& kept, const char* data, size_t n) {
    kept.append(data, n);
    if (kept.size() > 2 * kKeptOutput) kept.erase(0, kept.size() - kKeptOutput);
}

// Starts argv[0] with stdin from /dev/null and stdout and stderr into the returned pipe.
pid_t spawn_captured(const std::vector<std::string>& args, int& read_fd) {
    int fds[2];
    if (::pipe2(fds, O_CLOEXEC) != 0)
        throw OutputError(std::string("cannot run ffmpeg: pipe: ") + std::strerror(errno));
    std::vector<char*> argv;
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    posix_spawn_file_actions_t files;
    posix_spawn_file_actions_init(&files);
    posix_spawn_file_actions_addopen(&files, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_adddup2(&files, fds[1], 1);
    posix_spawn_file_actions_adddup2(&files, fds[1], 2);
    pid_t pid = -1;
    const int error = posix_spawn(&pid, args[0].c_str(), &files, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&files);
    ::close(fds[1]);
    if (error != 0) {
        ::close(fds[0]);
        throw InputError(args[0] + ": cannot run: " + std::strerror(error) + "; " + kInstall);
    }
    read_fd = fds[0];
    return pid;
}

// Runs the program to its end, its output captured; a true stop_requested kills it.
ChildRun run_captured(const std::vector<std::string>& args,
                      const std::function<bool()>& stop_requested) {
    int fd = -1;
    const pid_t pid = spawn_captured(args, fd);
    ChildRun run;
    char buf[4096];
    for (;;) {
        // Killed, the program's output no longer matters, and a process it started could hold
        // the pipe open: reading stops here.
        if (stop_requested && stop_requested()) {
            run.stopped = true;
            ::kill(pid, SIGKILL);
            break;
        }
        pollfd p{fd, POLLIN, 0};
        const int ready = ::poll(&p, 1, kPollMs);
        if (ready < 0 && errno != EINTR) break;
        if (ready <= 0) continue;  // a timeout, or the signal stop_requested sees
        const ssize_t n = ::read(fd, buf, sizeof buf);
        if (n > 0)
            keep_tail(run.output, buf, size_t(n));
        else if (n == 0 || errno != EINTR)
            break;
    }
    ::close(fd);
    int status = 0;
    while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    if (WIFEXITED(status)) run.status = WEXITSTATUS(status);
    if (WIFSIGNALED(status)) run.signal = WTERMSIG(status);
    // A Ctrl-C reaches the whole process group: the program may have ended of the same signal
    // before it was seen here.
    if (stop_requested && stop_requested()) run.stopped = true;
    return run;
}

std::string describe_failure(const ChildRun& run) {
    std::string what = run.signal
                           ? "ffmpeg was killed by signal " + std::to_string(run.signal)
                           : "ffmpeg failed (exit status " + std::to_string(run.status) + ")";
    const std::string line = last_error_line(run.output);
    return line.empty() ? what : what + ": " + line;
}

void check_crf(MovieFormat format, int crf) {
    if (crf == -1) return;
    if (format == MovieFormat::gif)
        throw InputError("--crf " + std::to_string(crf) +
                         ": a gif has no quality setting (its palette is computed)");
    const int most = format == MovieFormat::mp4 ? 51 : 63;
    if (crf < 0 || crf > most)
        throw InputError("--crf " + std::to_string(crf) + ": expected 0 (best) to " +
                         std::to_string(most) + " for ." +
                         (format == MovieFormat::mp4 ? "mp4 (H.264)" : "webm (VP9)"));
}

// ffmpeg runs and has the encoder the format needs.
void check_encoder(const std::string& ffmpeg, MovieFormat format) {
    const ChildRun run = run_captured({ffmpeg, "-hide_banner", "-nostdin", "-encoders"}, {});
    if (run.status != 0)
        throw InputError(ffmpeg + " does not run as ffmpeg: " + describe_failure(run) + "; " +
                         kInstall);
    const std::string name = encoder_of(format);
    if (run.output.find(" " + name + " ") == std::string::npos)
        throw InputError(ffmpeg + " has no " + name + " encoder, which a ." +
                         (format == MovieFormat::mp4    ? "mp4"
                          : format == MovieFormat::webm ? "webm"
                                                        : "gif") +
                         " movie needs; " + kInstall);
}

void check_target(const MovieSpec& spec) {
    const PathLookup l = look_up(spec.path);
    if (!l.problem.empty()) throw InputError(spec.path + ": " + l.problem);
    if (fs::is_directory(l.status))
        throw InputError(spec.path + ": is a directory, not a movie file");
    if (l.exists() && !spec.overwrite)
        throw InputError(spec.path + ": exists; pass --overwrite to replace it");
    fs::path dir = fs::path(spec.path).parent_path();
    if (dir.empty()) dir = ".";
    create_output_dir(dir);
    const fs::path probe = dir / (".deformray-probe-" + std::to_string(::getpid()));
    const int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) throw InputError(dir.string() + ": the movie's directory is not writable");
    ::close(fd);
    std::error_code ec;
    fs::remove(probe, ec);
}

// ffmpeg's image2 demuxer reading the frames, as numbered files from the first frame on.
std::vector<std::string> input_args(const MovieSpec& spec) {
    const FramePattern pattern(spec.frames_pattern);
    std::vector<std::string> a = {"-f", "image2", "-framerate", decimal(spec.fps)};
    // EXR frames hold linear light; the movie wants it sRGB-encoded, as PNG frames are.
    const std::string ext = lower_extension(pattern.path(spec.first));
    if (ext == ".exr") a.insert(a.begin(), {"-apply_trc", "iec61966_2_1"});
    if (pattern.has_frame_field()) {
        a.insert(a.end(), {"-start_number", std::to_string(spec.first), "-start_number_range", "1",
                           "-i", ffmpeg_file(pattern.printf_spelling())});
    } else {
        a.insert(a.end(), {"-pattern_type", "none", "-i", ffmpeg_file(pattern.path(spec.first))});
    }
    return a;
}

// BT.709 both in the conversion and in the tags, so players do not guess the matrix.
const std::vector<std::string> kBt709 = {"-colorspace", "bt709",      "-color_primaries",
                                         "bt709",       "-color_trc", "bt709"};
const std::string kToYuv = "scale=out_color_matrix=bt709:out_range=tv,format=yuv420p";

std::vector<std::string> codec_args(MovieFormat format, int crf, ImageSize size) {
    std::vector<std::string> a;
    if (format == MovieFormat::mp4) {
        // H.264 in 4:2:0 needs even sizes: pad by one pixel and repeat the last column or row
        // into it, which keeps every rendered pixel as it is (scaling would resample them all).
        std::string filter = kToYuv;
        const int right = size.width % 2, bottom = size.height % 2;
        if (right || bottom)
            filter = "pad=" + std::to_string(size.width + right) + ":" +
                     std::to_string(size.height + bottom) +
                     ":0:0,fillborders=right=" + std::to_string(right) +
                     ":bottom=" + std::to_string(bottom) + ":mode=smear," + filter;
        a = {"-vf",      filter,    "-c:v",      "libx264",
             "-preset",  "medium",  "-crf",      std::to_string(crf),
             "-pix_fmt", "yuv420p", "-movflags", "+faststart",
             "-f",       "mp4"};
        a.insert(a.end(), kBt709.begin(), kBt709.end());
    } else if (format == MovieFormat::webm) {
        // -b:v 0 makes libvpx's crf a constant quality rather than a bitrate cap.
        a = {"-vf", kToYuv, "-c:v", "libvpx-vp9", "-crf", std::to_string(crf), "-b:v", "0"};
        // Row-based threading: libvpx otherwise uses one thread per tile column, few at small
        // sizes.
        a.insert(a.end(), {"-row-mt", "1", "-pix_fmt", "yuv420p", "-f", "webm"});
        a.insert(a.end(), kBt709.begin(), kBt709.end());
    } else {
        a = {"-filter_complex", "[0:v]split[a][b];[a]palettegen[p];[b][p]paletteuse", "-f", "gif"};
    }
    return a;
}

// The finished movie in place: replacing the target only when asked, and never racing another
// writer into replacing it otherwise.
void publish(const fs::path& temp, const MovieSpec& spec) {
    int error = 0;
    if (spec.overwrite) {
        if (::rename(temp.c_str(), spec.path.c_str()) != 0) error = errno;
    } else if (::renameat2(AT_FDCWD, temp.c_str(), AT_FDCWD, spec.path.c_str(), RENAME_NOREPLACE) !=
               0) {
        error = errno;
        // A file system without RENAME_NOREPLACE: the target was checked before encoding.
        if (error == EINVAL && !path_exists(spec.path))
            error = ::rename(temp.c_str(), spec.path.c_str()) != 0 ? errno : 0;
    }
    if (error == EEXIST)
        throw OutputError(spec.path +
                          ": appeared while encoding; it is kept and the new movie "
                          "discarded (pass --overwrite to replace it)");
    if (error)
        throw OutputError(spec.path +
                          ": cannot move the finished movie into place: " + std::strerror(error));
}

}  // namespace

MovieFormat movie_format(const std::string& path) {
    const std::string ext = lower_extension(path);
    if (ext == ".mp4") return MovieFormat::mp4;
    if (ext == ".webm") return MovieFormat::webm;
    if (ext == ".gif") return MovieFormat::gif;
    throw InputError(path + ": a movie must be .mp4 (H.264), .webm (VP9) or .gif, not '" + ext +
                     "'");
}

int default_crf(MovieFormat format) {
    switch (format) {
        case MovieFormat::mp4:
            return 18;  // x264's "visually lossless" end of the scale
        case MovieFormat::webm:
            return 31;  // what the libvpx documentation suggests for VP9
        case MovieFormat::gif:
            return -1;
    }
    return -1;
}

std::string find_ffmpeg() {
    if (const char* env = std::getenv("DEFORMRAY_FFMPEG"); env && *env) {
        if (!is_executable_file(env))
            throw InputError(std::string("DEFORMRAY_FFMPEG=") + env +
                             ": not an executable file; unset it to use ffmpeg from PATH, or " +
                             kInstall);
        return env;
    }
    const char* path = std::getenv("PATH");
    std::string dirs = path ? path : "";
    for (size_t start = 0; start <= dirs.size();) {
        size_t end = dirs.find(':', start);
        if (end == std::string::npos) end = dirs.size();
        const std::string dir = end > start ? dirs.substr(start, end - start) : ".";
        const std::string candidate = dir + "/ffmpeg";
        if (is_executable_file(candidate)) return candidate;
        start = end + 1;
    }
    throw InputError(std::string("ffmpeg is not on PATH, and a movie needs it: ") + kInstall);
}

std::string check_movie(const MovieSpec& spec) {
    const MovieFormat format = movie_format(spec.path);
    check_crf(format, spec.crf);
    if (lower_extension(spec.frames_pattern) == ".hdr")
        throw InputError(spec.frames_pattern +
                         ": ffmpeg reads no Radiance .hdr frames; render .exr frames for a movie");
    const std::string ffmpeg = find_ffmpeg();
    check_encoder(ffmpeg, format);
    check_target(spec);
    return ffmpeg;
}

MovieResult encode_movie(const MovieSpec& spec, const std::string& ffmpeg,
                         const std::function<bool()>& stop_requested) {
    const MovieFormat format = movie_format(spec.path);
    const int crf = spec.crf >= 0 ? spec.crf : default_crf(format);
    const ImageSize size = image_size(FramePattern(spec.frames_pattern).path(spec.first));
    const bool even = format == MovieFormat::mp4;
    MovieResult result{false, size.width, size.height, size.width + (even && size.width % 2),
                       size.height + (even && size.height % 2)};

    const fs::path temp = temp_beside(fs::path(spec.path));
    std::vector<std::string> args = {ffmpeg,     "-nostdin",  "-hide_banner",
                                     "-nostats", "-loglevel", "error"};
    for (const auto& part : {input_args(spec), codec_args(format, crf, size)})
        args.insert(args.end(), part.begin(), part.end());
    args.insert(args.end(), {"-frames:v", std::to_string(spec.count), "-y", ffmpeg_file(temp)});
    try {
        const ChildRun run = run_captured(args, stop_requested);
        std::error_code ec;
        if (run.stopped) {
            fs::remove(temp, ec);
            result.stopped = true;
            return result;
        }
        if (run.status != 0) throw OutputError(spec.path + ": " + describe_failure(run));
        if (!fs::is_regular_file(temp, ec))
            throw OutputError(spec.path + ": ffmpeg exited without writing the movie");
        publish(temp, spec);
        for (const std::string& stale : partial_files(spec.path)) fs::remove(stale, ec);
    } catch (...) {
        std::error_code ignore;
        fs::remove(temp, ignore);
        throw;
    }
    return result;
}

}  // namespace dr
