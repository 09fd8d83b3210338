// deformray-bench: build, refit and primary-ray figures for procedural tori of given sizes; with
// the `embree` subcommand, deformray against Embree on deforming meshes (embree_bench.cpp). It
// prints figures (the median of --runs runs) and asserts nothing; tests assert behaviour.
#include <sys/resource.h>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <numbers>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "base/stopwatch.h"
#include "bvh/mesh_bvh.h"
#include "bvh/metrics.h"
#include "embree_bench.h"
#include "geom/mesh.h"
#include "io/file_checks.h"
#include "trace/simd_isa.h"
#include "trace/trace.h"
#include "workload.h"

namespace {

using namespace dr;

struct Args {
    std::string sizes = "100k,1M,4M";
    int runs = 5;
    int threads = 0;  // 0: every core
    int resolution = 512;
    BuildOptions options;
    std::string builder;  // empty: the midpoint and SAH rows only
    bool packets = true;  // false: rays one by one
};

std::vector<uint64_t> parse_sizes(const std::string& list) {
    std::vector<uint64_t> sizes;
    std::stringstream in(list);
    for (std::string item; std::getline(in, item, ',');)
        sizes.push_back(dr::bench::parse_count(item, "--sizes"));
    if (sizes.empty()) throw InputError("--sizes: empty list");
    return sizes;
}

// A pinhole camera 45 degrees above the mesh's middle, close enough that the mesh's widest
// horizontal extent fills the view: most primary rays then hit, as in a framed shot.
struct Camera {
    glm::vec3 eye, corner, du, dv;  // ray through pixel (x, y): corner + (x+.5) du + (y+.5) dv

    Camera(const Aabb& box, int resolution) {
        constexpr float kFovDeg = 40.f;
        const glm::vec3 at = box.center();
        const float half_width = 0.5f * std::max(box.extent().x, box.extent().z);
        const float half = std::tan(0.5f * kFovDeg * std::numbers::pi_v<float> / 180.f);
        const glm::vec3 back = glm::normalize(glm::vec3(0, 1, 1));
        eye = at + back * (half_width / half);
        const glm::vec3 right = glm::normalize(glm::cross(glm::vec3(0, 1, 0), back));
        const glm::vec3 up = glm::cross(back, right);
        du = right * (2 * half / float(resolution));
        dv = -up * (2 * half / float(resolution));
        corner = -back - right * half + up * half;
    }
    Ray ray(int x, int y) const {
        Ray r;
        r.origin = eye;
        r.dir = glm::normalize(corner + (float(x) + .5f) * du + (float(y) + .5f) * dv);
        return r;
    }
};

struct TraceTally {
    TraceCounters counters;
    uint64_t hits = 0;
};

struct TraceResult {
    double ms = 0;
    TraceTally tally;
};

// The rays of a quad of kQuadW x kQuadH pixels at (x0, y0), clipped to the image: one packet, as
// the renderer traces them (render/render.cpp).
constexpr int kQuadW = 4, kQuadH = 2;
static_assert(kQuadW * kQuadH == kRaysPerPacket, "a quad is one packet");

uint64_t trace_quad(const MeshTraceTree& tree, const Camera& cam, int res, int x0, int y0,
                    bool packets, TraceCounters& counters) {
    Ray rays[kRaysPerPacket];
    int n = 0;
    for (int y = y0; y < std::min(y0 + kQuadH, res); ++y)
        for (int x = x0; x < std::min(x0 + kQuadW, res); ++x) rays[n++] = cam.ray(x, y);
    Hit hits[kRaysPerPacket];
    if (packets)
        trace_closest_packet(tree, rays, n, hits, counters);
    else
        for (int i = 0; i < n; ++i) hits[i] = trace_closest(tree, rays[i], counters);
    return uint64_t(std::count_if(hits, hits + n, [](const Hit& h) { return h.found(); }));
}

// One image of primary rays in packets of a quad's pixels (or one by one), rows of quads in
// parallel; each thread tallies its own counters so that no counter is shared (and contended)
// between threads.
TraceResult trace_image(const MeshTraceTree& tree, const Camera& cam, int res, bool packets) {
    tbb::enumerable_thread_specific<TraceTally> local;
    Stopwatch clock;
    const int quad_rows = (res + kQuadH - 1) / kQuadH;
    tbb::parallel_for(tbb::blocked_range<int>(0, quad_rows), [&](const tbb::blocked_range<int>& r) {
        TraceTally& tally = local.local();
        for (int qy = r.begin(); qy < r.end(); ++qy)
            for (int x = 0; x < res; x += kQuadW)
                tally.hits += trace_quad(tree, cam, res, x, qy * kQuadH, packets, tally.counters);
    });
    TraceResult result{clock.ms(), {}};
    for (const TraceTally& t : local) {
        result.tally.counters += t.counters;
        result.tally.hits += t.hits;
    }
    return result;
}

// One line of the table; a figure that does not apply to the line is absent.
struct Row {
    std::string tree;
    std::optional<double> first_build_ms, build_ms, refit_ms;
    double sah_cost = 0, mrays = 0, boxes_per_ray = 0, tris_per_ray = 0, hit_percent = 0;
};

// A tree's SAH cost, and its tracing speed and work per ray over the camera's image, through its
// trace tree (as the renderer traces).
void measure_tree(const Bvh& bvh, const MeshTraceTree& tree, const Camera& cam, const Args& a,
                  Row& row) {
    std::vector<double> ms;
    TraceTally tally;  // the same rays every run, so any run's counts will do
    for (int r = 0; r < a.runs; ++r) {
        const TraceResult t = trace_image(tree, cam, a.resolution, a.packets);
        ms.push_back(t.ms);
        tally = t.tally;
    }
    const double rays = double(a.resolution) * a.resolution;
    row.mrays = rays / (median(ms) * 1e3);
    row.boxes_per_ray = double(tally.counters.box_tests) / rays;
    row.tris_per_ray = double(tally.counters.tri_tests) / rays;
    row.hit_percent = 100.0 * double(tally.hits) / rays;
    row.sah_cost = compute_metrics(bvh).sah_cost;
}

// Builds `runs` times and keeps the last tree. The timed build is the renderer's: the triangle
// boxes, the binary tree and the trace tree derived from it, reusing their memory and a
// workspace's, as a tree rebuilt every frame does; the first build (fresh memory, page faults
// included) is reported apart.
Bvh measure_build(const TriangleMesh& mesh, BuildOptions options, SplitStrategy s, const Args& a,
                  Row& row, MeshTraceTree& trace) {
    options.strategy = s;
    row.tree = to_string(s);
    std::vector<double> ms;
    Bvh bvh;
    BuildWorkspace workspace;
    for (int r = 0; r < a.runs; ++r) {
        Stopwatch clock;
        rebuild_mesh_tree(bvh, trace, mesh, options, workspace);
        ms.push_back(clock.ms());
    }
    row.first_build_ms = ms.front();
    if (ms.size() > 1) ms.erase(ms.begin());
    row.build_ms = median(ms);
    return bvh;
}

// Deforms with a new phase each run, then refits both trees as the renderer does; only the
// refit is timed.
void measure_refit(Bvh& bvh, MeshTraceTree& trace, TriangleMesh& mesh, const Args& a, Row& row) {
    row.tree = "sah+refit";
    std::vector<double> ms;
    for (int r = 0; r < a.runs; ++r) {
        dr::bench::apply_wave(mesh, 0.7f * float(r + 1));
        Stopwatch clock;
        refit_mesh_tree(bvh, trace, mesh);
        ms.push_back(clock.ms());
    }
    row.refit_ms = median(ms);
}

void print_table_header() {
    std::printf("%10s  %-10s %9s %9s %9s %9s %8s %10s %9s %6s\n", "triangles", "tree", "1st build",
                "build ms", "refit ms", "SAH cost", "Mrays/s", "boxes/ray", "tris/ray", "hit %");
}

std::string cell(const std::optional<double>& v) {
    char buf[32];
    if (v)
        std::snprintf(buf, sizeof buf, "%.2f", *v);
    else
        std::snprintf(buf, sizeof buf, "-");
    return buf;
}

void print_row(size_t triangles, const Row& r) {
    std::printf("%10zu  %-10s %9s %9s %9s %9.2f %8.3f %10.1f %9.2f %6.1f\n", triangles,
                r.tree.c_str(), cell(r.first_build_ms).c_str(), cell(r.build_ms).c_str(),
                cell(r.refit_ms).c_str(), r.sah_cost, r.mrays, r.boxes_per_ray, r.tris_per_ray,
                r.hit_percent);
    std::fflush(stdout);  // rows of large meshes take a while: show each as it is done
}

// build_bvh alone over precomputed triangle boxes, reusing a tree's and a workspace's memory:
// the builder's own cost. Builds with `options` and with SAH's alternate, so that a change in the
// machine's load falls on both; returns the median of each, the first builds (fresh memory) left
// out.
std::pair<double, double> builder_ms(const std::vector<Aabb>& boxes, const BuildOptions& options,
                                     const Args& a) {
    BuildOptions sah = options;
    sah.strategy = SplitStrategy::sah;
    std::vector<double> own_ms, sah_ms;
    Bvh own_tree, sah_tree;
    BuildWorkspace own_ws, sah_ws;
    for (int r = 0; r <= a.runs; ++r) {
        Stopwatch own_clock;
        build_bvh(boxes, options, own_ws, own_tree);
        own_ms.push_back(own_clock.ms());
        Stopwatch sah_clock;
        build_bvh(boxes, sah, sah_ws, sah_tree);
        sah_ms.push_back(sah_clock.ms());
    }
    own_ms.erase(own_ms.begin());
    sah_ms.erase(sah_ms.begin());
    return {median(own_ms), median(sah_ms)};
}

// One line comparing `row`'s builder with SAH: the builder alone, the whole rebuild (boxes,
// binary tree, trace tree) and the SAH cost, each with its ratio to SAH's.
void print_comparison(const TriangleMesh& mesh, SplitStrategy s, const Row& row, const Row& sah,
                      const Args& a) {
    BuildOptions options = a.options;
    options.strategy = s;
    const auto [own, base] = builder_ms(triangle_boxes(mesh), options, a);
    std::printf(
        "%10s  %s against sah: build_bvh %.2f / %.2f ms = %.3fx, whole rebuild %.2f / %.2f ms = "
        "%.3fx, SAH cost %.2f / %.2f = %.3fx\n",
        "", to_string(s), own, base, own / base, *row.build_ms, *sah.build_ms,
        *row.build_ms / *sah.build_ms, row.sah_cost, sah.sah_cost, row.sah_cost / sah.sah_cost);
    std::fflush(stdout);
}

// midpoint and SAH trees (and --builder's, if another) traced on the rest pose, then the SAH tree
// refit to a wave and traced on the deformed pose (what a refit-only policy traces).
// Returns the mesh's triangle count.
size_t bench_size(uint64_t target, const Args& a) {
    TriangleMesh mesh = dr::bench::make_bench_torus(target);
    const Camera cam(mesh.bounds(), a.resolution);
    std::vector<SplitStrategy> builders = {SplitStrategy::midpoint, SplitStrategy::sah};
    std::optional<SplitStrategy> compared;
    if (!a.builder.empty()) compared = parse_split_strategy(a.builder);
    if (compared == SplitStrategy::lbvh) builders.push_back(SplitStrategy::lbvh);
    Bvh sah_tree;
    MeshTraceTree sah_trace;
    Row sah_row, compared_row;
    for (SplitStrategy s : builders) {
        Row row;
        MeshTraceTree trace;
        Bvh bvh = measure_build(mesh, a.options, s, a, row, trace);
        measure_tree(bvh, trace, cam, a, row);
        print_row(mesh.triangle_count(), row);
        if (compared == s) compared_row = row;
        if (s == SplitStrategy::sah) {
            sah_row = row;
            sah_tree = std::move(bvh);
            sah_trace = std::move(trace);
        }
    }
    if (compared) print_comparison(mesh, *compared, compared_row, sah_row, a);
    Row row;
    measure_refit(sah_tree, sah_trace, mesh, a, row);
    measure_tree(sah_tree, sah_trace, cam, a, row);
    print_row(mesh.triangle_count(), row);
    return mesh.triangle_count();
}

// The process's peak resident memory so far, in bytes.
double peak_rss_bytes() {
    rusage u{};
    getrusage(RUSAGE_SELF, &u);
    return double(u.ru_maxrss) * 1024.0;
}

int run(const Args& a) {
    check_build_options(a.options);
    try {
        if (!a.builder.empty()) parse_split_strategy(a.builder);
    } catch (const InputError& e) {
        throw InputError(std::string("--builder: ") + e.what());
    }
    const std::vector<uint64_t> sizes = parse_sizes(a.sizes);
    std::unique_ptr<tbb::global_control> limit;
    if (a.threads > 0)
        limit = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                      size_t(a.threads));
    const size_t threads =
        tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism);
    std::printf(
        "deformray-bench: %zu threads (machine: %u cores), %s traversal, leaf size %d, %d SAH "
        "bins, %dx%d primary rays %s, median of %d runs (build ms: rebuilds reusing their "
        "memory; 1st build: fresh memory)\n",
        threads, std::thread::hardware_concurrency(), to_string(trace_isa()), a.options.leaf_size,
        a.options.sah_bins, a.resolution, a.resolution,
        a.packets ? "in packets of 4x2 pixels" : "one by one", a.runs);
    print_table_header();
    const double at_start = peak_rss_bytes();
    for (uint64_t n : sizes) {
        const size_t triangles = bench_size(n, a);
        // Sizes in increasing order make the peak this size's: mesh, both trees, workspace.
        const double peak = peak_rss_bytes();
        std::printf("%10s  peak RSS %.0f MB, %.0f bytes per triangle above the program's start\n",
                    "", peak / 1048576.0, (peak - at_start) / double(triangles));
    }
    return 0;
}

void add_flags(CLI::App& app, Args& a) {
    app.add_option("--sizes", a.sizes, "triangle counts, comma-separated (k, M suffixes)")
        ->capture_default_str();
    app.add_option("--runs", a.runs, "runs per figure; each figure is their median")
        ->check(CLI::Range(1, 1000))
        ->capture_default_str();
    app.add_option("--threads", a.threads, "worker threads (0: every core)")
        ->check(CLI::Range(0, 4096))
        ->capture_default_str();
    app.add_option("--leaf-size", a.options.leaf_size, "most triangles per leaf (1-255)")
        ->capture_default_str();
    app.add_option("--bins", a.options.sah_bins, "SAH bins per axis (2-256)")
        ->capture_default_str();
    app.add_option("--builder", a.builder,
                   "also compare this builder with sah (midpoint, sah or lbvh): lbvh gets its "
                   "own row, and each size a line of build times and SAH cost ratios");
    app.add_option("--resolution", a.resolution, "primary rays per image side")
        ->check(CLI::Range(1, 16384))
        ->capture_default_str();
    app.add_flag("!--no-packets", a.packets,
                 "rays one by one, not in packets of 4x2 pixels as the renderer traces them");
}

}  // namespace

int main(int argc, char** argv) {
    CLI::App app{"deformray-bench: build, refit and trace figures for procedural meshes"};
    Args args;
    add_flags(app, args);
    dr::bench::EmbreeArgs embree_args;
    CLI::App* embree = app.add_subcommand(
        "embree", "deformray against Embree 3 on deforming meshes (W1, explode, twist)");
    dr::bench::add_embree_flags(*embree, embree_args);
    app.fallthrough();
    std::string simd = "auto";
    app.add_option("--simd", simd,
                   "deformray's traversal instruction set: auto, sse2, avx2 or avx512")
        ->check(CLI::IsMember(dr::simd_isa_names()))
        ->capture_default_str();
    try {
        app.parse(argc, argv);
    } catch (const CLI::CallForHelp& e) {
        return app.exit(e);
    } catch (const CLI::ParseError& e) {
        // Exit status 2 for bad input, as deformray itself does.
        std::fprintf(stderr, "deformray-bench: %s (see --help)\n",
                     dr::terminal_safe(e.what()).c_str());
        return 2;
    }
    try {
        dr::set_trace_isa(*dr::parse_simd_isa(simd));
        return embree->parsed() ? dr::bench::run_embree_bench(embree_args) : run(args);
    } catch (const dr::InputError& e) {
        std::fprintf(stderr, "deformray-bench: %s\n", dr::terminal_safe(e.what()).c_str());
        return 2;
    } catch (const std::invalid_argument& e) {
        std::fprintf(stderr, "deformray-bench: --simd %s: %s\n", dr::terminal_safe(simd).c_str(),
                     dr::terminal_safe(e.what()).c_str());
        return 2;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "deformray-bench: internal error: %s\n",
                     dr::terminal_safe(e.what()).c_str());
        return 1;
    }
}
