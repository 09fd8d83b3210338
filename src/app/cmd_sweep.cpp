// `deformray sweep`: render one sequence under several rebuild policies, check that every policy
// produced the same images, and tabulate which renders the sequence fastest.
#include <tbb/global_control.h>

#include <cstdio>
#include <filesystem>
#include <map>
#include <optional>
#include <string_view>

#include "app/cli_flags.h"
#include "app/commands.h"
#include "app/frame_loop.h"
#include "app/interrupt.h"
#include "base/stopwatch.h"
#include "io/file_checks.h"
#include "io/frame_pattern.h"
#include "io/image_io.h"

namespace dr::app {

namespace {

namespace fs = std::filesystem;

// Exit status when policies disagree on an image: a tree bug, not a user error.
constexpr int kMismatchExit = 3;

struct SweepArgs {
    std::string sequence, policies, frames, resolution, out_dir, csv, json, break_policy;
    std::string clock = "wall";
    int repeat = 1, samples = 0, threads = 0;
    bool quiet = false;
};

struct PolicyResult {
    std::string policy;
    std::vector<LoopTotals> runs;
    std::vector<std::vector<FrameStats>> frames;  // per run
    std::vector<uint64_t> hashes;                 // per frame, from the first run
    bool best = false;

    double med(double (*get)(const LoopTotals&)) const {
        std::vector<double> v;
        for (const LoopTotals& t : runs) v.push_back(get(t));
        return median(v);
    }
    double total_s() const {
        return med([](const LoopTotals& t) { return t.total_ms() * 1e-3; });
    }
    double build_s() const {
        return med([](const LoopTotals& t) { return t.build_ms * 1e-3; });
    }
    double refit_s() const {
        return med([](const LoopTotals& t) { return t.refit_ms * 1e-3; });
    }
    double render_s() const {
        return med([](const LoopTotals& t) { return t.render_ms * 1e-3; });
    }
    double mrays() const {
        return med([](const LoopTotals& t) {
            return t.render_ms > 0 ? double(t.rays) / (t.render_ms * 1e3) : 0.0;
        });
    }
    double sah_ratio() const {
        return med([](const LoopTotals& t) { return t.frames ? t.sah_ratio_sum / t.frames : 1.0; });
    }
    uint32_t rebuilds() const { return runs.empty() ? 0 : runs.front().rebuilds; }
    // Per-frame time of one kind, the median over the runs.
    double frame_med(size_t f, double FrameStats::*field) const {
        std::vector<double> v;
        for (const auto& run : frames) v.push_back(run[f].*field);
        return median(v);
    }
};

uint64_t image_hash(const Image& img) {
    const std::string_view bytes(reinterpret_cast<const char*>(img.rgb.data()),
                                 img.rgb.size() * sizeof(float));
    return std::hash<std::string_view>{}(bytes);
}

std::string dir_name(const std::string& policy) {
    std::string s = policy;
    for (char& c : s)
        if (c == ':' || c == '+' || c == '/') c = '_';
    return s;
}

// Damages the tree that rays walk so that it misses what it holds: the sweep's self-check must
// notice.
void break_tree(Scene& scene) {
    for (MeshObject& obj : scene.meshes) {
        if (obj.tree.trace().empty()) continue;
        WideNode& n = obj.tree.trace().wide.nodes[0];
        for (int a = 0; a < 3; ++a) n.hi[a][0] = n.lo[a][0];
        return;
    }
}

// One run of one policy, added to its result. Images are written and hashed on the first run.
void sweep_once(const SweepArgs& a, const RebuildPolicy& policy, const std::vector<int>& todo,
                int run, PolicyResult& result) {
    Sequence seq = load_sequence(a.sequence);
    if (a.samples > 0) seq.settings.samples = a.samples;
    apply_resolution(a.resolution, seq.settings);
    LoopOptions options;
    options.stop_requested = [] { return interrupt_signal() != 0; };
    if (!a.break_policy.empty() && a.break_policy == policy.spelling())
        options.after_update = break_tree;
    std::optional<FramePattern> pattern;
    if (!a.out_dir.empty() && run == 0)
        pattern.emplace(
            (fs::path(a.out_dir) / dir_name(policy.spelling()) / "frame.####.png").string());
    if (pattern) create_output_dir(fs::path(pattern->path(0)).parent_path());
    std::vector<FrameStats> rows;
    result.runs.push_back(run_frames(seq, policy, todo, options, [&](const FrameOutput& out) {
        rows.push_back(out.row);
        if (run == 0) result.hashes.push_back(image_hash(out.image));
        if (pattern) write_image(out.image, pattern->path(out.frame));
    }));
    result.frames.push_back(std::move(rows));
}

// Runs are interleaved, run r visiting the policies in an order rotated by r: a slow spell of a
// shared machine, or a warm cache, then falls on every policy alike instead of on one.
std::vector<PolicyResult> sweep_all(const SweepArgs& a, const std::vector<RebuildPolicy>& policies,
                                    const std::vector<int>& todo) {
    std::vector<PolicyResult> results(policies.size());
    for (size_t i = 0; i < policies.size(); ++i) results[i].policy = policies[i].spelling();
    for (int run = 0; run < a.repeat; ++run)
        for (size_t k = 0; k < policies.size(); ++k) {
            const size_t i = (k + size_t(run)) % policies.size();
            if (!a.quiet)
                std::fprintf(stderr, "sweep: run %d/%d: %s\n", run + 1, a.repeat,
                             policies[i].spelling().c_str());
            sweep_once(a, policies[i], todo, run, results[i]);
            if (interrupt_signal() != 0) return {};
        }
    return results;
}

// Every policy must have rendered the same pixels: ties, samples and shading do not depend on
// the tree, so a difference is a tree bug.
void check_identical(const std::vector<PolicyResult>& results, const std::vector<int>& todo) {
    for (size_t p = 1; p < results.size(); ++p)
        for (size_t f = 0; f < todo.size(); ++f)
            if (results[p].hashes[f] != results[0].hashes[f]) {
                std::fprintf(stderr,
                             "deformray: sweep: frame %d differs between policies '%s' and '%s': "
                             "the trees disagree (a bug)\n",
                             todo[f], results[0].policy.c_str(), results[p].policy.c_str());
                std::exit(kMismatchExit);
            }
}

void print_table(const std::vector<PolicyResult>& results, const SweepArgs& a) {
    std::printf("%-24s %8s %9s %9s %9s %9s %9s %9s\n", "policy", "rebuilds", "build s", "refit s",
                "render s", "total s", "Mrays/s", "SAH ratio");
    for (const PolicyResult& r : results)
        std::printf("%-24s %8u %9.3f %9.3f %9.3f %9.3f %9.2f %9.3f%s\n", r.policy.c_str(),
                    r.rebuilds(), r.build_s(), r.refit_s(), r.render_s(), r.total_s(), r.mrays(),
                    r.sah_ratio(), r.best ? "  <- best" : "");
    const std::string runs =
        a.repeat > 1 ? "median of " + std::to_string(a.repeat) + " interleaved runs" : "one run";
    std::printf("(%s; %s time; total = build + refit + render; images identical across policies)\n",
                runs.c_str(), a.clock == "cpu" ? "process CPU" : "wall");
}

std::FILE* open_out(const std::string& path) {
    std::FILE* f = std::fopen(path.c_str(), "w");
    if (!f) throw InputError(path + ": cannot be opened for writing");
    return f;
}

void write_csv(const std::string& path, const std::vector<PolicyResult>& results,
               const std::vector<int>& todo) {
    std::FILE* f = open_out(path);
    std::fprintf(
        f, "policy,rebuilds,build_s,refit_s,render_s,total_s,mrays_per_s,mean_sah_ratio,best\n");
    for (const PolicyResult& r : results)
        std::fprintf(f, "%s,%u,%.6f,%.6f,%.6f,%.6f,%.4f,%.6f,%d\n", r.policy.c_str(), r.rebuilds(),
                     r.build_s(), r.refit_s(), r.render_s(), r.total_s(), r.mrays(), r.sah_ratio(),
                     int(r.best));
    std::fclose(f);
    const fs::path frames_path = fs::path(path).replace_extension(".frames.csv");
    f = open_out(frames_path.string());
    std::fprintf(f,
                 "policy,frame,action,build_ms,refit_ms,render_ms,rays_per_s,sah_ratio,volume_"
                 "ratio,image_hash\n");
    for (const PolicyResult& r : results)
        for (size_t i = 0; i < todo.size(); ++i) {
            const FrameStats& row = r.frames[0][i];
            std::fprintf(f, "%s,%d,%s,%.4f,%.4f,%.4f,%.1f,%.6f,%.6f,%016llx\n", r.policy.c_str(),
                         todo[i], row.action.c_str(), r.frame_med(i, &FrameStats::build_ms),
                         r.frame_med(i, &FrameStats::refit_ms),
                         r.frame_med(i, &FrameStats::render_ms), row.rays_per_s, row.sah_ratio,
                         row.volume_ratio, (unsigned long long)r.hashes[i]);
        }
    std::fclose(f);
}

void write_json(const std::string& path, const SweepArgs& a,
                const std::vector<PolicyResult>& results, const std::vector<int>& todo) {
    std::FILE* f = open_out(path);
    std::fprintf(f,
                 "{\n  \"sequence\": %s,\n  \"repeat\": %d,\n  \"clock\": \"%s\",\n  "
                 "\"policies\": [\n",
                 json_quote(a.sequence).c_str(), a.repeat, a.clock.c_str());
    for (size_t p = 0; p < results.size(); ++p) {
        const PolicyResult& r = results[p];
        std::fprintf(f,
                     "    {\"policy\": %s, \"rebuilds\": %u, \"build_s\": %.6f, \"refit_s\": %.6f, "
                     "\"render_s\": %.6f, \"total_s\": %.6f, \"mrays_per_s\": %.4f, "
                     "\"mean_sah_ratio\": %.6f, \"best\": %s,\n     \"frames\": [\n",
                     json_quote(r.policy).c_str(), r.rebuilds(), r.build_s(), r.refit_s(),
                     r.render_s(), r.total_s(), r.mrays(), r.sah_ratio(),
                     r.best ? "true" : "false");
        for (size_t i = 0; i < todo.size(); ++i) {
            const FrameStats& row = r.frames[0][i];
            std::fprintf(f,
                         "       {\"frame\": %d, \"action\": \"%s\", \"build_ms\": %.4f, "
                         "\"refit_ms\": %.4f, "
                         "\"render_ms\": %.4f, \"rays_per_s\": %.1f, \"sah_ratio\": %.6f, "
                         "\"volume_ratio\": %.6f, \"image_hash\": \"%016llx\"}%s\n",
                         todo[i], row.action.c_str(), r.frame_med(i, &FrameStats::build_ms),
                         r.frame_med(i, &FrameStats::refit_ms),
                         r.frame_med(i, &FrameStats::render_ms), row.rays_per_s, row.sah_ratio,
                         row.volume_ratio, (unsigned long long)r.hashes[i],
                         i + 1 < todo.size() ? "," : "");
        }
        std::fprintf(f, "     ]}%s\n", p + 1 < results.size() ? "," : "");
    }
    std::fprintf(f, "  ]\n}\n");
    std::fclose(f);
}

int run_sweep(const SweepArgs& a) {
    catch_interrupts();
    const std::vector<RebuildPolicy> policies = parse_policy_list(a.policies);
    Sequence probe = load_sequence(a.sequence);
    apply_resolution(a.resolution, probe.settings);
    const FrameRange range = parse_frames(a.frames, probe.settings);
    std::vector<int> todo;
    for (int f = range.first; f <= range.last; ++f) todo.push_back(f);
    std::optional<tbb::global_control> threads;
    if (a.threads > 0) threads.emplace(tbb::global_control::max_allowed_parallelism, a.threads);
    if (a.clock == "cpu") measure_clock() = MeasureClock::process_cpu;
    std::vector<PolicyResult> results = sweep_all(a, policies, todo);
    // A comparison of cut-short runs would mislead, so an interrupted sweep reports nothing.
    if (interrupt_signal() != 0) {
        std::fprintf(stderr, "deformray: sweep interrupted (signal %d); nothing reported\n",
                     interrupt_signal());
        return exit_status_for_signal(interrupt_signal());
    }
    check_identical(results, todo);
    size_t best = 0;
    for (size_t i = 1; i < results.size(); ++i)
        if (results[i].total_s() < results[best].total_s()) best = i;
    results[best].best = true;
    print_table(results, a);
    if (!a.csv.empty()) write_csv(a.csv, results, todo);
    if (!a.json.empty()) write_json(a.json, a, results, todo);
    return 0;
}

}  // namespace

Action add_sweep(CLI::App& app) {
    auto a = std::make_shared<SweepArgs>();
    CLI::App* cmd =
        app.add_subcommand("sweep", "render a sequence under several rebuild policies and compare");
    cmd->add_option("SEQUENCE", a->sequence, "sequence file (.toml)")->required();
    cmd->add_option("--policies", a->policies,
                    "comma-separated policies, e.g. refit,rebuild,every:10,auto")
        ->required();
    cmd->add_option("--frames", a->frames, "inclusive frame range A:B (default: all)");
    cmd->add_option("--resolution", a->resolution, "image size WxH");
    cmd->add_option("--samples", a->samples, "samples per pixel")->check(CLI::Range(1, 65536));
    cmd->add_option("--repeat", a->repeat, "runs per policy; figures are medians")
        ->check(CLI::Range(1, 1000));
    cmd->add_option("--threads", a->threads, "at most this many threads")
        ->check(CLI::Range(1, 4096));
    cmd->add_option("-o,--output", a->out_dir,
                    "also write each policy's images under DIR/<policy>/");
    cmd->add_option("--csv", a->csv, "per-policy table; per-frame rows go to <name>.frames.csv");
    cmd->add_option("--json", a->json, "per-policy and per-frame data");
    cmd->add_option("--clock", a->clock,
                    "what times are measured in: wall, or cpu (the process's CPU time, steadier "
                    "on a shared machine; auto decides from it too)")
        ->check(CLI::IsMember({"wall", "cpu"}));
    cmd->add_flag("-q,--quiet", a->quiet, "no progress lines");
    // A test-only hook: damage this policy's tree each frame, so the mismatch check must fire.
    cmd->add_option("--test-break-tree", a->break_policy)->group("");
    return [a] { return run_sweep(*a); };
}

}  // namespace dr::app
