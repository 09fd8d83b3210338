// `deformray plan`: how to split a sequence over a render farm. Renders the first frame of the
// range (every chunk's first frame builds its trees from scratch, the costliest kind of frame)
// and the one after it (the steady state under the policy), with scene loading and image writing
// included, and estimates each chunk's time and peak memory from them.
#include <sys/resource.h>
#include <tbb/global_control.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>

#include "app/cli_flags.h"
#include "app/commands.h"
#include "app/frame_loop.h"
#include "base/stopwatch.h"
#include "io/frame_pattern.h"
#include "io/image_io.h"
#include "io/sequence.h"
#include "io/stats.h"
#include "policy/policy.h"

namespace dr::app {

namespace {

namespace fs = std::filesystem;

struct PlanArgs {
    std::string sequence, frames, json;
    SettingsFlags settings;
    int chunks = 0, threads = 0;
};

struct Measurement {
    double load_s = 0;        // reading the sequence and its meshes: once per chunk
    double first_s = 0;       // a chunk's first frame: trees built, rendered, written
    double next_s = 0;        // a following frame under the policy (first_s if there is none)
    double rss_load_mib = 0;  // peak resident memory once the scene is loaded
    double rss_peak_mib = 0;  // peak resident memory after the frames
    int threads = 0;
};

double peak_rss_mib() {
    rusage u{};
    ::getrusage(RUSAGE_SELF, &u);
    return double(u.ru_maxrss) / 1024.0;  // Linux reports KiB
}

struct ChunkEstimate {
    FrameRange range;
    double seconds;
};

struct Loaded {
    Sequence seq;
    FrameRange range;
    double load_s, rss_load_mib;
};

// What a task does before its first frame: read the sequence and its meshes, apply the flags.
Loaded load(const PlanArgs& a) {
    Stopwatch clock;
    Sequence seq = load_sequence(a.sequence);
    a.settings.apply(seq.settings);
    const FrameRange range = parse_frames(a.frames, seq.settings);
    check_chunk_count("--chunks " + std::to_string(a.chunks), a.chunks, range);
    return {std::move(seq), range, clock.ms() * 1e-3, peak_rss_mib()};
}

// The first frame and the next one, each written to a scratch file of the output's format
// (encoding a 4K PNG is part of a frame's cost).
Measurement measure(Loaded& l) {
    const SequenceSettings& s = l.seq.settings;
    const RebuildPolicy policy = RebuildPolicy::parse(s.policy);
    const std::string target = FramePattern(s.pattern).path(l.range.first);
    check_image_format(target);
    const fs::path scratch =
        fs::temp_directory_path() /
        ("deformray-plan-" + std::to_string(::getpid()) + fs::path(target).extension().string());
    std::vector<int> frames{l.range.first};
    if (l.range.count() > 1) frames.push_back(l.range.first + 1);
    std::vector<double> seconds;
    Stopwatch clock;
    double previous = 0;
    run_frames(l.seq, policy, frames, LoopOptions{}, [&](const FrameOutput& out) {
        write_image(out.image, scratch.string());
        const double now = clock.ms() * 1e-3;
        seconds.push_back(now - previous);
        previous = now;
    });
    std::error_code ec;
    fs::remove(scratch, ec);
    Measurement m;
    m.load_s = l.load_s;
    m.rss_load_mib = l.rss_load_mib;
    m.first_s = seconds.front();
    m.next_s = seconds.back();
    m.rss_peak_mib = peak_rss_mib();
    m.threads =
        int(tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism));
    return m;
}

std::vector<ChunkEstimate> estimate(const Measurement& m, FrameRange range, int chunks) {
    std::vector<ChunkEstimate> out;
    for (int k = 0; k < chunks; ++k) {
        const FrameRange r = chunk_range(range, k, chunks);
        out.push_back({r, m.load_s + m.first_s + double(r.count() - 1) * m.next_s});
    }
    return out;
}

// Job limits with headroom for slower nodes and noisy neighbours: 1.5x the longest chunk plus a
// minute, whole minutes; 1.25x the peak memory, whole MiB.
std::string sbatch_limits(const Measurement& m, const std::vector<ChunkEstimate>& chunks) {
    double longest = 0;
    for (const ChunkEstimate& c : chunks) longest = std::max(longest, c.seconds);
    const long minutes = long(std::ceil((1.5 * longest + 60.0) / 60.0));
    char buf[64];
    std::snprintf(buf, sizeof buf, "--time=%ld:%02ld:00 --mem=%ldM", minutes / 60, minutes % 60,
                  long(std::ceil(1.25 * m.rss_peak_mib)));
    return buf;
}

void print_plan(const PlanArgs& a, const SequenceSettings& s, const Measurement& m,
                FrameRange range, const std::vector<ChunkEstimate>& chunks) {
    std::printf("plan: %s, frames %d:%d (%d), %dx%d, %d spp, policy %s, %d threads\n",
                a.sequence.c_str(), range.first, range.last, range.count(), s.width, s.height,
                s.samples, s.policy.c_str(), m.threads);
    std::printf(
        "measured: load %.3f s (%.0f MiB); frame %d (builds the trees) %.3f s; next frame "
        "%.3f s; peak %.0f MiB\n",
        m.load_s, m.rss_load_mib, range.first, m.first_s, m.next_s, m.rss_peak_mib);
    std::printf("%5s  %-13s  %6s  %10s  %8s\n", "chunk", "frames", "count", "est. s", "peak MiB");
    double total = 0;
    for (size_t k = 0; k < chunks.size(); ++k) {
        const ChunkEstimate& c = chunks[k];
        const std::string span = std::to_string(c.range.first) + ":" + std::to_string(c.range.last);
        std::printf("%5zu  %-13s  %6d  %10.1f  %8.0f\n", k, span.c_str(), c.range.count(),
                    c.seconds, m.rss_peak_mib);
        total += c.seconds;
    }
    std::printf("total %.1f task-seconds; per task, with headroom: %s\n", total,
                sbatch_limits(m, chunks).c_str());
}

void write_json(const std::string& path, const PlanArgs& a, const Measurement& m,
                const std::vector<ChunkEstimate>& chunks) {
    std::FILE* f = std::fopen(path.c_str(), "w");
    if (!f) throw InputError(path + ": cannot be opened for writing");
    std::fprintf(f,
                 "{\n  \"sequence\": %s,\n  \"threads\": %d,\n  \"load_s\": %.6f,\n"
                 "  \"first_frame_s\": %.6f,\n  \"next_frame_s\": %.6f,\n"
                 "  \"load_rss_mib\": %.1f,\n  \"peak_rss_mib\": %.1f,\n  \"chunks\": [\n",
                 json_quote(a.sequence).c_str(), m.threads, m.load_s, m.first_s, m.next_s,
                 m.rss_load_mib, m.rss_peak_mib);
    for (size_t k = 0; k < chunks.size(); ++k)
        std::fprintf(f,
                     "    {\"chunk\": %zu, \"first\": %d, \"last\": %d, \"frames\": %d, "
                     "\"seconds\": %.3f, \"peak_rss_mib\": %.1f}%s\n",
                     k, chunks[k].range.first, chunks[k].range.last, chunks[k].range.count(),
                     chunks[k].seconds, m.rss_peak_mib, k + 1 < chunks.size() ? "," : "");
    std::fprintf(f, "  ]\n}\n");
    if (std::fclose(f) != 0) throw InputError(path + ": write failed");
}

int run_plan(const PlanArgs& a) {
    std::optional<tbb::global_control> threads;
    if (a.threads > 0) threads.emplace(tbb::global_control::max_allowed_parallelism, a.threads);
    Loaded loaded = load(a);
    const Measurement m = measure(loaded);
    const std::vector<ChunkEstimate> chunks = estimate(m, loaded.range, a.chunks);
    print_plan(a, loaded.seq.settings, m, loaded.range, chunks);
    if (!a.json.empty()) write_json(a.json, a, m, chunks);
    return 0;
}

}  // namespace

Action add_plan(CLI::App& app) {
    auto a = std::make_shared<PlanArgs>();
    CLI::App* cmd = app.add_subcommand(
        "plan", "split a sequence into chunks for a render farm, timing one frame to size them");
    cmd->add_option("SEQUENCE", a->sequence, "sequence file (.toml)")->required();
    cmd->add_option("--chunks", a->chunks, "number of chunks (job array tasks)")
        ->required()
        ->check(CLI::Range(1, 1000000));
    cmd->add_option("-o,--output", a->settings.pattern, "output pattern (its format is timed)");
    cmd->add_option("--frames", a->frames, "inclusive frame range A:B to split (default: all)");
    cmd->add_option("--policy", a->settings.policy, "rebuild policy");
    cmd->add_option("--resolution", a->settings.resolution, "image size WxH");
    cmd->add_option("--samples", a->settings.samples, "samples per pixel")
        ->check(CLI::Range(1, 65536));
    cmd->add_option("--threads", a->threads, "threads per task (default: all cores)")
        ->check(CLI::Range(1, 4096));
    cmd->add_option("--json", a->json, "also write the plan as JSON to this file");
    return [a] { return run_plan(*a); };
}

}  // namespace dr::app
