// `deformray sweep`: render one sequence under several rebuild policies, check that every policy
// produced the same images, and tabulate which renders the sequence fastest beside the ideal: a
// bound computed from the refit and rebuild runs, no policy's own run.
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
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

// Per frame, the ideal charges a freshly built tree's render at refit's cost: the cheaper of
// the two first builds, then refit's refit times, and rebuild's render times throughout. Refit
// is the cheapest update and a fresh build usually the fastest tree to render, so no policy
// should beat it; it is measured, not guaranteed (a refit tree may render as fast, and timings
// vary), and it renders nothing itself.
struct IdealFrame {
    double build_ms = 0, refit_ms = 0, render_ms = 0;
};

struct Ideal {
    const PolicyResult* refit = nullptr;
    const PolicyResult* rebuild = nullptr;
    std::vector<IdealFrame> frames;

    double sum(double IdealFrame::*field) const {
        double ms = 0;
        for (const IdealFrame& f : frames) ms += f.*field;
        return ms * 1e-3;
    }
    double build_s() const { return sum(&IdealFrame::build_ms); }
    double refit_s() const { return sum(&IdealFrame::refit_ms); }
    double render_s() const { return sum(&IdealFrame::render_ms); }
    double total_s() const { return build_s() + refit_s() + render_s(); }
    // NaN when the bound is zero, so that a ratio never divides by it.
    double ratio(const PolicyResult& r) const {
        const double t = total_s();
        return t > 0 ? r.total_s() / t : std::nan("");
    }
};

const PolicyResult* find_policy(const std::vector<PolicyResult>& results, const char* name) {
    for (const PolicyResult& r : results)
        if (r.policy == name) return &r;
    return nullptr;
}

std::optional<Ideal> compute_ideal(const std::vector<PolicyResult>& results, size_t frames) {
    Ideal ideal;
    ideal.refit = find_policy(results, "refit");
    ideal.rebuild = find_policy(results, "rebuild");
    if (!ideal.refit || !ideal.rebuild || frames == 0) return std::nullopt;
    ideal.frames.resize(frames);
    ideal.frames[0].build_ms = std::min(ideal.refit->frame_med(0, &FrameStats::build_ms),
                                        ideal.rebuild->frame_med(0, &FrameStats::build_ms));
    for (size_t i = 1; i < frames; ++i)
        ideal.frames[i].refit_ms = ideal.refit->frame_med(i, &FrameStats::refit_ms);
    for (size_t i = 0; i < frames; ++i)
        ideal.frames[i].render_ms = ideal.rebuild->frame_med(i, &FrameStats::render_ms);
    return ideal;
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

// A ratio to the ideal as printed in the table: "-" when there is none.
std::string ratio_text(const std::optional<Ideal>& ideal, const PolicyResult& r) {
    const double q = ideal ? ideal->ratio(r) : std::nan("");
    if (std::isnan(q)) return "-";
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.3f", q);
    return buf;
}

// The figures of the ideal that are not times: its builds are the first frame's, its rays and
// SAH ratio the rebuilt trees' it renders with.
uint32_t ideal_rebuilds(const Ideal& ideal) {
    return ideal.refit->frames[0][0].rebuilds;
}

void print_table(const std::vector<PolicyResult>& results, const std::optional<Ideal>& ideal,
                 const SweepArgs& a) {
    std::printf("%-24s %8s %9s %9s %9s %9s %9s %9s %9s\n", "policy", "rebuilds", "build s",
                "refit s", "render s", "total s", "/ideal", "Mrays/s", "SAH ratio");
    for (const PolicyResult& r : results)
        std::printf("%-24s %8u %9.3f %9.3f %9.3f %9.3f %9s %9.2f %9.3f%s\n", r.policy.c_str(),
                    r.rebuilds(), r.build_s(), r.refit_s(), r.render_s(), r.total_s(),
                    ratio_text(ideal, r).c_str(), r.mrays(), r.sah_ratio(),
                    r.best ? "  <- best" : "");
    if (ideal)
        std::printf("%-24s %8u %9.3f %9.3f %9.3f %9.3f %9.3f %9.2f %9.3f\n", "ideal",
                    ideal_rebuilds(*ideal), ideal->build_s(), ideal->refit_s(), ideal->render_s(),
                    ideal->total_s(), 1.0, ideal->rebuild->mrays(), ideal->rebuild->sah_ratio());
    const std::string runs =
        a.repeat > 1 ? "median of " + std::to_string(a.repeat) + " interleaved runs" : "one run";
    std::printf("(%s; %s time; total = build + refit + render; images identical across policies)\n",
                runs.c_str(), a.clock == "cpu" ? "process CPU" : "wall");
    if (ideal)
        std::printf(
            "(ideal, a bound that renders nothing: per frame, the cheaper first build, "
            "refit's refit and rebuild's render, medians over the runs)\n");
    else
        std::printf(
            "(no ideal row: it is made of the refit and rebuild runs; add both to "
            "--policies)\n");
}

std::FILE* open_out(const std::string& path) {
    std::FILE* f = std::fopen(path.c_str(), "w");
    if (!f) throw InputError(path + ": cannot be opened for writing");
    return f;
}

// A ratio as a CSV field or JSON value: empty, or null, when there is none.
std::string ratio_value(const std::optional<Ideal>& ideal, const PolicyResult& r, bool json) {
    const double q = ideal ? ideal->ratio(r) : std::nan("");
    if (std::isnan(q)) return json ? "null" : "";
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.6f", q);
    return buf;
}

// One per-frame row's figures; the ideal has no image, so its hash is given as empty text.
struct FrameLine {
    int frame;
    const char* action;
    double build_ms, refit_ms, render_ms;
    const FrameStats& row;  // the rays and ratios: the policy's first run's, the ideal's rebuild's
    std::string hash;
};

FrameLine policy_frame(const PolicyResult& r, size_t i, int frame) {
    char hash[20];
    std::snprintf(hash, sizeof hash, "%016llx", (unsigned long long)r.hashes[i]);
    const FrameStats& row = r.frames[0][i];
    return {frame,
            row.action.c_str(),
            r.frame_med(i, &FrameStats::build_ms),
            r.frame_med(i, &FrameStats::refit_ms),
            r.frame_med(i, &FrameStats::render_ms),
            row,
            hash};
}

FrameLine ideal_frame(const Ideal& ideal, size_t i, int frame) {
    const IdealFrame& f = ideal.frames[i];
    return {frame,       i == 0 ? "build" : "refit",  f.build_ms, f.refit_ms,
            f.render_ms, ideal.rebuild->frames[0][i], ""};
}

void csv_frame(std::FILE* f, const std::string& policy, const FrameLine& l) {
    std::fprintf(f, "%s,%d,%s,%.4f,%.4f,%.4f,%.1f,%.6f,%.6f,%s\n", policy.c_str(), l.frame,
                 l.action, l.build_ms, l.refit_ms, l.render_ms, l.row.rays_per_s, l.row.sah_ratio,
                 l.row.volume_ratio, l.hash.c_str());
}

void write_csv(const std::string& path, const std::vector<PolicyResult>& results,
               const std::optional<Ideal>& ideal, const std::vector<int>& todo) {
    std::FILE* f = open_out(path);
    std::fprintf(f,
                 "policy,rebuilds,build_s,refit_s,render_s,total_s,mrays_per_s,mean_sah_ratio,"
                 "best,ratio_to_ideal\n");
    for (const PolicyResult& r : results)
        std::fprintf(f, "%s,%u,%.6f,%.6f,%.6f,%.6f,%.4f,%.6f,%d,%s\n", r.policy.c_str(),
                     r.rebuilds(), r.build_s(), r.refit_s(), r.render_s(), r.total_s(), r.mrays(),
                     r.sah_ratio(), int(r.best), ratio_value(ideal, r, false).c_str());
    if (ideal)
        std::fprintf(f, "ideal,%u,%.6f,%.6f,%.6f,%.6f,%.4f,%.6f,0,%.6f\n", ideal_rebuilds(*ideal),
                     ideal->build_s(), ideal->refit_s(), ideal->render_s(), ideal->total_s(),
                     ideal->rebuild->mrays(), ideal->rebuild->sah_ratio(), 1.0);
    std::fclose(f);
    const fs::path frames_path = fs::path(path).replace_extension(".frames.csv");
    f = open_out(frames_path.string());
    std::fprintf(f,
                 "policy,frame,action,build_ms,refit_ms,render_ms,rays_per_s,sah_ratio,volume_"
                 "ratio,image_hash\n");
    for (const PolicyResult& r : results)
        for (size_t i = 0; i < todo.size(); ++i)
            csv_frame(f, r.policy, policy_frame(r, i, todo[i]));
    if (ideal)
        for (size_t i = 0; i < todo.size(); ++i)
            csv_frame(f, "ideal", ideal_frame(*ideal, i, todo[i]));
    std::fclose(f);
}

void json_frames(std::FILE* f, const std::vector<FrameLine>& lines) {
    for (size_t i = 0; i < lines.size(); ++i) {
        const FrameLine& l = lines[i];
        const std::string hash = l.hash.empty() ? "null" : "\"" + l.hash + "\"";
        std::fprintf(f,
                     "       {\"frame\": %d, \"action\": \"%s\", \"build_ms\": %.4f, "
                     "\"refit_ms\": %.4f, \"render_ms\": %.4f, \"rays_per_s\": %.1f, "
                     "\"sah_ratio\": %.6f, \"volume_ratio\": %.6f, \"image_hash\": %s}%s\n",
                     l.frame, l.action, l.build_ms, l.refit_ms, l.render_ms, l.row.rays_per_s,
                     l.row.sah_ratio, l.row.volume_ratio, hash.c_str(),
                     i + 1 < lines.size() ? "," : "");
    }
}

// The figures of one entry of the JSON's "policies" list, the ideal's included.
struct JsonEntry {
    std::string policy;
    uint32_t rebuilds;
    double build_s, refit_s, render_s, total_s, mrays, sah;
    bool best;
    std::string ratio;
    std::vector<FrameLine> frames;
};

void json_entry(std::FILE* f, const JsonEntry& e, bool last) {
    std::fprintf(f,
                 "    {\"policy\": %s, \"rebuilds\": %u, \"build_s\": %.6f, \"refit_s\": %.6f, "
                 "\"render_s\": %.6f, \"total_s\": %.6f, \"mrays_per_s\": %.4f, "
                 "\"mean_sah_ratio\": %.6f, \"best\": %s, \"ratio_to_ideal\": %s,\n     "
                 "\"frames\": [\n",
                 json_quote(e.policy).c_str(), e.rebuilds, e.build_s, e.refit_s, e.render_s,
                 e.total_s, e.mrays, e.sah, e.best ? "true" : "false", e.ratio.c_str());
    json_frames(f, e.frames);
    std::fprintf(f, "     ]}%s\n", last ? "" : ",");
}

std::vector<JsonEntry> json_entries(const std::vector<PolicyResult>& results,
                                    const std::optional<Ideal>& ideal,
                                    const std::vector<int>& todo) {
    std::vector<JsonEntry> out;
    for (const PolicyResult& r : results) {
        JsonEntry e{
            r.policy,    r.rebuilds(), r.build_s(),   r.refit_s(), r.render_s(),
            r.total_s(), r.mrays(),    r.sah_ratio(), r.best,      ratio_value(ideal, r, true),
            {}};
        for (size_t i = 0; i < todo.size(); ++i) e.frames.push_back(policy_frame(r, i, todo[i]));
        out.push_back(std::move(e));
    }
    if (!ideal) return out;
    JsonEntry e{"ideal",
                ideal_rebuilds(*ideal),
                ideal->build_s(),
                ideal->refit_s(),
                ideal->render_s(),
                ideal->total_s(),
                ideal->rebuild->mrays(),
                ideal->rebuild->sah_ratio(),
                false,
                "1.000000",
                {}};
    for (size_t i = 0; i < todo.size(); ++i) e.frames.push_back(ideal_frame(*ideal, i, todo[i]));
    out.push_back(std::move(e));
    return out;
}

void write_json(const std::string& path, const SweepArgs& a,
                const std::vector<PolicyResult>& results, const std::optional<Ideal>& ideal,
                const std::vector<int>& todo) {
    const std::vector<JsonEntry> entries = json_entries(results, ideal, todo);
    std::FILE* f = open_out(path);
    std::fprintf(f,
                 "{\n  \"sequence\": %s,\n  \"repeat\": %d,\n  \"clock\": \"%s\",\n  "
                 "\"policies\": [\n",
                 json_quote(a.sequence).c_str(), a.repeat, a.clock.c_str());
    for (size_t p = 0; p < entries.size(); ++p) json_entry(f, entries[p], p + 1 == entries.size());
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
    const std::optional<Ideal> ideal = compute_ideal(results, todo.size());
    print_table(results, ideal, a);
    if (!a.csv.empty()) write_csv(a.csv, results, ideal, todo);
    if (!a.json.empty()) write_json(a.json, a, results, ideal, todo);
    return 0;
}

}  // namespace

Action add_sweep(CLI::App& app) {
    auto a = std::make_shared<SweepArgs>();
    CLI::App* cmd =
        app.add_subcommand("sweep", "render a sequence under several rebuild policies and compare");
    cmd->add_option("SEQUENCE", a->sequence, "sequence file (.toml)")->required();
    cmd->add_option("--policies", a->policies,
                    "comma-separated policies, e.g. refit,rebuild,every:10,auto; with refit and "
                    "rebuild among them the table adds the row 'ideal' (per frame, the cheaper "
                    "first build, refit's refit and rebuild's render: a bound that renders "
                    "nothing) and each policy's total as a ratio to it; without either, no ideal "
                    "row and a line saying so, since adding them would cost runs not asked for")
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
