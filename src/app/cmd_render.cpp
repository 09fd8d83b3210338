// `deformray render`: a sequence file in, a numbered image sequence out.
#include <tbb/global_control.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <optional>

#include "app/commands.h"
#include "base/stopwatch.h"
#include "io/frame_pattern.h"
#include "io/image_io.h"
#include "io/sequence.h"
#include "io/stats.h"
#include "policy/policy.h"
#include "render/render.h"
#include "scene/frame_update.h"

namespace dr::app {

namespace {

namespace fs = std::filesystem;

struct RenderArgs {
    std::string sequence, pattern, frames, policy, resolution, stats;
    int samples = 0, threads = 0;
    bool resume = false, overwrite = false, quiet = false;
};

struct FrameRange {
    int first, last;
};

FrameRange parse_frames(const std::string& text, const SequenceSettings& s) {
    if (text.empty()) return {s.first_frame, s.last_frame()};
    const size_t colon = text.find(':');
    auto number = [&](const std::string& part) {
        size_t used = 0;
        int v = 0;
        try {
            v = std::stoi(part, &used);
        } catch (const std::exception&) {
            used = std::string::npos;
        }
        if (part.empty() || used != part.size())
            throw InputError("--frames " + text + ": expected A:B (inclusive) or a single frame");
        return v;
    };
    FrameRange r;
    r.first = number(text.substr(0, colon));
    r.last = colon == std::string::npos ? r.first : number(text.substr(colon + 1));
    if (r.first > r.last) throw InputError("--frames " + text + ": the range is empty (A > B)");
    if (r.first < s.first_frame || r.last > s.last_frame())
        throw InputError("--frames " + text + ": outside the sequence's frames " +
                         std::to_string(s.first_frame) + ":" + std::to_string(s.last_frame()));
    return r;
}

void apply_resolution(const std::string& text, SequenceSettings& s) {
    if (text.empty()) return;
    int w = 0, h = 0;
    char x = 0, extra = 0;
    if (std::sscanf(text.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || (x != 'x' && x != 'X') ||
        w < 1 || h < 1 || w > 32768 || h > 32768)
        throw InputError("--resolution " + text + ": expected WxH, e.g. 800x600");
    s.width = w;
    s.height = h;
}

// Which frames to render, after checking every target up front: an existing frame is an error
// unless --overwrite replaces it or --resume keeps it (when complete).
std::vector<int> frames_to_render(const FramePattern& pattern, FrameRange range,
                                  const SequenceSettings& s, const RenderArgs& a) {
    std::vector<int> todo;
    for (int f = range.first; f <= range.last; ++f) {
        const std::string path = pattern.path(f);
        if (!fs::exists(path) || a.overwrite) {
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

// Reports an unwritable output directory before any frame is rendered.
void check_output_dir(const std::string& first_path) {
    fs::path dir = fs::path(first_path).parent_path();
    if (dir.empty()) dir = ".";
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec)
        throw InputError(dir.string() + ": cannot create the output directory: " + ec.message());
    const fs::path probe = dir / (".deformray-probe-" + std::to_string(::getpid()));
    std::FILE* f = std::fopen(probe.c_str(), "w");
    if (!f) throw InputError(dir.string() + ": the output directory is not writable");
    std::fclose(f);
    fs::remove(probe, ec);
}

struct Totals {
    int frames = 0;
    uint32_t rebuilds = 0, refits = 0;
    double build_ms = 0, refit_ms = 0, render_ms = 0, wall_ms = 0;
    uint64_t rays = 0, box_tests = 0, tri_tests = 0;
};

FrameStats frame_row(int frame, const TreeFrameStats& t, double render_ms,
                     const RenderCounters& c) {
    FrameStats r;
    r.frame = frame;
    r.action = t.rebuilds > 0 ? "build" : "refit";
    r.rebuilds = t.rebuilds;
    r.refits = t.refits;
    r.topology_changes = t.topology_changes;
    r.deform_ms = t.deform_ms;
    r.build_ms = t.build_ms;
    r.refit_ms = t.refit_ms;
    r.render_ms = render_ms;
    r.rays = c.rays();
    r.rays_per_s = render_ms > 0 ? c.rays() / (render_ms * 1e-3) : 0;
    const double n = double(std::max<uint64_t>(c.rays(), 1));
    r.box_tests_per_ray = (c.primary.box_tests + c.shadow.box_tests) / n;
    r.tri_tests_per_ray = (c.primary.tri_tests + c.shadow.tri_tests) / n;
    r.sah_cost = t.sah_cost;
    r.volume = t.volume;
    r.sah_ratio = t.sah_ratio;
    r.volume_ratio = t.volume_ratio;
    return r;
}

void print_summary(const Totals& t, const std::string& policy) {
    const double n = double(std::max<uint64_t>(t.rays, 1));
    std::fprintf(stderr,
                 "rendered %d frames (policy %s): %u rebuilds, %u refits; build %.3f s, refit "
                 "%.3f s, render %.3f s, wall %.3f s; %.2f Mrays/s; %.1f box and %.1f triangle "
                 "tests per ray\n",
                 t.frames, policy.c_str(), t.rebuilds, t.refits, t.build_ms * 1e-3,
                 t.refit_ms * 1e-3, t.render_ms * 1e-3, t.wall_ms * 1e-3,
                 t.render_ms > 0 ? t.rays / (t.render_ms * 1e3) : 0.0, t.box_tests / n,
                 t.tri_tests / n);
}

int run_render(const RenderArgs& a) {
    Sequence seq = load_sequence(a.sequence);
    SequenceSettings& s = seq.settings;
    if (!a.pattern.empty()) s.pattern = a.pattern;
    if (!a.policy.empty()) s.policy = a.policy;
    if (a.samples > 0) s.samples = a.samples;
    apply_resolution(a.resolution, s);
    const RebuildPolicy policy = RebuildPolicy::parse(s.policy);
    const FrameRange range = parse_frames(a.frames, s);
    const FramePattern pattern(s.pattern);
    if (!pattern.has_frame_field() && range.last > range.first)
        throw InputError(
            "output pattern '" + s.pattern + "' has no frame field (#### or %04d) but " +
            std::to_string(range.last - range.first + 1) + " frames are to be rendered");
    check_image_format(pattern.path(range.first));
    const std::vector<int> todo = frames_to_render(pattern, range, s, a);
    check_output_dir(pattern.path(range.first));
    std::optional<StatsWriter> stats;
    if (!a.stats.empty()) stats.emplace(a.stats);
    std::optional<tbb::global_control> threads;
    if (a.threads > 0) threads.emplace(tbb::global_control::max_allowed_parallelism, a.threads);

    const bool progress = !a.quiet && ::isatty(STDERR_FILENO);
    Totals totals;
    Stopwatch wall;
    for (size_t i = 0; i < todo.size(); ++i) {
        const int frame = todo[i];
        Stopwatch frame_clock;
        const TreeFrameStats tree =
            update_scene(seq.scene, frame, s.time_of(frame), policy, s.build);
        RenderCounters counters;
        RenderSettings rs{s.width, s.height, s.samples, uint32_t(frame)};
        Stopwatch render_clock;
        const Image image = render_frame(seq.scene, rs, counters);
        const double render_ms = render_clock.ms();
        write_image(image, pattern.path(frame));
        const FrameStats row = frame_row(frame, tree, render_ms, counters);
        if (stats) stats->add(row);
        totals.frames++;
        totals.rebuilds += tree.rebuilds;
        totals.refits += tree.refits;
        totals.build_ms += tree.build_ms;
        totals.refit_ms += tree.refit_ms;
        totals.render_ms += render_ms;
        totals.rays += counters.rays();
        totals.box_tests += counters.primary.box_tests + counters.shadow.box_tests;
        totals.tri_tests += counters.primary.tri_tests + counters.shadow.tri_tests;
        if (progress) {
            const double per = wall.ms() / double(i + 1);
            std::fprintf(stderr, "\rframe %zu/%zu (%d)  %.0f ms/frame  ETA %.1f s   ", i + 1,
                         todo.size(), frame, frame_clock.ms(),
                         per * double(todo.size() - i - 1) * 1e-3);
        }
    }
    totals.wall_ms = wall.ms();
    if (progress) std::fputc('\n', stderr);
    if (stats) stats->close();
    if (!a.quiet) {
        if (todo.size() < size_t(range.last - range.first + 1))
            std::fprintf(stderr, "resume: %zu frames already complete, skipped\n",
                         size_t(range.last - range.first + 1) - todo.size());
        print_summary(totals, s.policy);
    }
    return 0;
}

}  // namespace

Action add_render(CLI::App& app) {
    auto a = std::make_shared<RenderArgs>();
    CLI::App* cmd = app.add_subcommand("render", "render a sequence file to numbered images");
    cmd->add_option("SEQUENCE", a->sequence, "sequence file (.toml)")->required();
    cmd->add_option("-o,--output", a->pattern, "output pattern; #### or %04d is the frame number");
    cmd->add_option("--frames", a->frames, "inclusive frame range A:B (default: all)");
    cmd->add_option("--policy", a->policy,
                    "rebuild policy, e.g. refit, rebuild, every:10, volume:1.5+every:20");
    cmd->add_option("--resolution", a->resolution, "image size WxH");
    cmd->add_option("--samples", a->samples, "samples per pixel")->check(CLI::Range(1, 65536));
    cmd->add_option("--threads", a->threads, "at most this many threads (default: all cores)")
        ->check(CLI::Range(1, 4096));
    cmd->add_option("--stats", a->stats, "per-frame statistics file (.csv or .json)");
    cmd->add_flag("--resume", a->resume, "skip frames whose images are already complete");
    cmd->add_flag("--overwrite", a->overwrite, "replace existing frames");
    cmd->add_flag("-q,--quiet", a->quiet, "no progress and no summary");
    return [a] { return run_render(*a); };
}

}  // namespace dr::app
