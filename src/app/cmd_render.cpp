// `deformray render`: a sequence file in, a numbered image sequence out.
#include <tbb/global_control.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <optional>
#include <set>

#include "app/cli_flags.h"
#include "app/commands.h"
#include "app/frame_loop.h"
#include "app/interrupt.h"
#include "base/stopwatch.h"
#include "io/file_checks.h"
#include "io/frame_pattern.h"
#include "io/image_io.h"
#include "io/sequence.h"
#include "io/stats.h"
#include "policy/policy.h"
#include "render/render.h"

namespace dr::app {

namespace {

namespace fs = std::filesystem;

struct RenderArgs {
    std::string sequence, frames, chunk, stats, aov, movie;
    SettingsFlags settings;
    int threads = 0, crf = -1;
    bool resume = false, overwrite = false, quiet = false;
};

// The cost AOV's path: beside the frame, ".cost" before the extension.
std::string cost_path(const std::string& frame_path) {
    const fs::path p(frame_path);
    return (p.parent_path() / (p.stem().string() + ".cost" + p.extension().string())).string();
}

// Which frames to render, after checking every target up front: an existing frame is an error
// unless --overwrite replaces it or --resume keeps it (when complete).
std::vector<int> frames_to_render(const FramePattern& pattern, FrameRange range,
                                  const SequenceSettings& s, const RenderArgs& a) {
    std::vector<int> todo;
    for (int f = range.first; f <= range.last; ++f) {
        const std::string path = pattern.path(f);
        if (a.overwrite || !path_exists(path)) {
            todo.push_back(f);
        } else if (a.resume) {
            if (!image_complete(path, s.width, s.height)) todo.push_back(f);
        } else {
            throw InputError(path +
                             ": exists; pass --overwrite to replace it or --resume to "
                             "skip finished frames");
        }
    }
    return todo;
}

// Creates every frame's directory (a frame field may sit in a directory name) and reports an
// unwritable one before any frame is rendered.
void check_output_dirs(const FramePattern& pattern, const std::vector<int>& frames) {
    std::set<fs::path> dirs;
    for (int f : frames) {
        fs::path dir = fs::path(pattern.path(f)).parent_path();
        dirs.insert(dir.empty() ? fs::path(".") : dir);
    }
    for (const fs::path& dir : dirs) {
        create_output_dir(dir);
        const fs::path probe = dir / (".deformray-probe-" + std::to_string(::getpid()));
        std::FILE* f = std::fopen(probe.c_str(), "w");
        if (!f) throw InputError(dir.string() + ": the output directory is not writable");
        std::fclose(f);
        std::error_code ec;
        fs::remove(probe, ec);
    }
}

// The movie --movie asks for, checked before any frame is rendered; none when there is nothing
// to encode. Like a frame, an existing movie is an error unless --overwrite replaces it or
// --resume keeps it: it was renamed into place whole, so it is a finished encode.
std::optional<MovieSpec> movie_to_encode(const RenderArgs& a, const SequenceSettings& s,
                                         FrameRange range, std::string& ffmpeg) {
    if (a.movie.empty()) {
        if (a.crf != -1) throw InputError("--crf: is the quality of --movie, which is not given");
        return std::nullopt;
    }
    if (!a.chunk.empty())
        throw InputError(
            "--movie with --chunk: a chunk is part of the frames; encode them all "
            "once the chunks are done, with `deformray movie`");
    MovieSpec spec{a.movie, s.pattern, range.first, range.count(), s.fps, a.crf, a.overwrite};
    if (a.resume && !a.overwrite && path_exists(a.movie)) {
        movie_format(a.movie);
        if (!a.quiet)
            std::fprintf(stderr, "resume: %s exists, kept\n", terminal_safe(a.movie).c_str());
        return std::nullopt;
    }
    ffmpeg = check_movie(spec);
    return spec;
}

int run_render(const RenderArgs& a) {
    catch_interrupts();
    Sequence seq = load_sequence(a.sequence);
    SequenceSettings& s = seq.settings;
    a.settings.apply(s);
    a.settings.apply_shutter(seq);
    const RebuildPolicy policy = RebuildPolicy::parse(s.policy);
    FrameRange range = parse_frames(a.frames, s);
    if (!a.chunk.empty()) range = parse_chunk(a.chunk, range);
    const FramePattern pattern(s.pattern);
    if (!pattern.has_frame_field() && range.last > range.first)
        throw InputError(
            "output pattern '" + s.pattern + "' has no frame field (#### or %04d) but " +
            std::to_string(range.last - range.first + 1) + " frames are to be rendered");
    check_image_format(pattern.path(range.first));
    const std::vector<int> todo = frames_to_render(pattern, range, s, a);
    check_output_dirs(pattern, todo);
    std::string ffmpeg;
    const std::optional<MovieSpec> movie = movie_to_encode(a, s, range, ffmpeg);
    std::optional<StatsWriter> stats;
    if (!a.stats.empty()) stats.emplace(a.stats);
    std::optional<tbb::global_control> threads;
    if (a.threads > 0) threads.emplace(tbb::global_control::max_allowed_parallelism, a.threads);

    LoopOptions options;
    options.progress = !a.quiet && ::isatty(STDERR_FILENO);
    options.cost_aov = a.aov == "cost";
    options.stop_requested = [] { return interrupt_signal() != 0; };
    const LoopTotals totals = run_frames(seq, policy, todo, options, [&](const FrameOutput& out) {
        const std::string path = pattern.path(out.frame);
        write_image(out.image, path);
        if (out.cost) write_image(cost_heat_map(*out.cost, s.width, s.height), cost_path(path));
        if (stats) stats->add(out.row);
    });
    if (stats) stats->close();
    if (totals.stopped) {
        std::fprintf(stderr,
                     "deformray: interrupted (signal %d) after %d of %zu frames; rerun with "
                     "--resume to finish\n",
                     interrupt_signal(), totals.frames, todo.size());
        return exit_status_for_signal(interrupt_signal());
    }
    if (!a.quiet) {
        if (int(todo.size()) < range.count())
            std::fprintf(stderr, "resume: %d frames already complete, skipped\n",
                         range.count() - int(todo.size()));
        print_totals(totals, s.policy);
    }
    return movie ? encode_frames(*movie, ffmpeg, a.quiet) : 0;
}

}  // namespace

Action add_render(CLI::App& app) {
    auto a = std::make_shared<RenderArgs>();
    CLI::App* cmd = app.add_subcommand("render", "render a sequence file to numbered images");
    cmd->add_option("SEQUENCE", a->sequence, "sequence file (.toml)")->required();
    cmd->add_option("-o,--output", a->settings.pattern,
                    "output pattern; #### or %04d is the frame number");
    cmd->add_option("--frames", a->frames, "inclusive frame range A:B (default: all)");
    cmd->add_option("--chunk", a->chunk,
                    "render only chunk K of N (K from 0) of the frames, for a job array");
    cmd->add_option("--policy", a->settings.policy,
                    "rebuild policy, e.g. refit, rebuild, every:10, volume:1.5+every:20");
    cmd->add_option("--resolution", a->settings.resolution, "image size WxH");
    cmd->add_option("--samples", a->settings.samples, "samples per pixel")
        ->check(CLI::Range(1, 65536));
    cmd->add_option("--shutter", a->settings.shutter,
                    "exposure OPEN,CLOSE in frames from the frame's time, e.g. -0.25,0.25 "
                    "(overrides camera.shutter)");
    cmd->add_option("--motion-steps", a->settings.motion_steps,
                    "deformer evaluations across the shutter (overrides camera.motion_steps)")
        ->check(CLI::Range(2, kMaxMotionSteps));
    cmd->add_option("--threads", a->threads, "at most this many threads (default: all cores)")
        ->check(CLI::Range(1, 4096));
    cmd->add_option("--stats", a->stats, "per-frame statistics file (.csv or .json)");
    cmd->add_option("--aov", a->aov,
                    "also write an AOV beside each frame: cost (box + triangle tests per pixel, "
                    "as <frame>.cost.<ext>)")
        ->check(CLI::IsMember({"cost"}));
    cmd->add_option("--movie", a->movie,
                    "then encode the frames as a movie with ffmpeg: .mp4 (H.264), .webm (VP9) or "
                    ".gif");
    cmd->add_option("--crf", a->crf,
                    "the movie's quality, lower is better: .mp4 0-51 (default 18), .webm 0-63 "
                    "(default 31)");
    cmd->add_flag("--resume", a->resume,
                  "skip frames whose images are already complete (and keep an existing movie)");
    cmd->add_flag("--overwrite", a->overwrite, "replace existing frames (and movie)");
    cmd->add_flag("-q,--quiet", a->quiet, "no progress and no summary");
    return [a] { return run_render(*a); };
}

}  // namespace dr::app
