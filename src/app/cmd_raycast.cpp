// `deformray raycast`: trace rays from a file against one mesh and print one line per ray, for
// checking the tree from outside the program (and, with --build-on, a refit tree against a fresh
// one).
#include <cstdio>
#include <memory>

#include "app/commands.h"
#include "base/stopwatch.h"
#include "bvh/mesh_bvh.h"
#include "io/mesh_io.h"
#include "io/rays_file.h"
#include "trace/trace.h"

namespace dr::app {

namespace {

struct RaycastArgs {
    std::string mesh, rays, build_on;
    std::string walk = "wide";
    bool any = false, quiet = false;
    TreeFlags tree;
};

// The rays' answers on the binary tree itself, the tree the contract is stated on (docs/design.md).
void trace_binary(const Bvh& bvh, const TriangleMesh& mesh, const std::vector<Ray>& rays, bool any,
                  std::vector<Hit>& hits, bool* blocked, TraceCounters& total) {
    for (size_t i = 0; i < rays.size(); ++i) {
        if (any)
            blocked[i] = trace_any(bvh, mesh, rays[i], total);
        else
            hits[i] = trace_closest(bvh, mesh, rays[i], total);
    }
}

// The same on the renderer's trace tree (8-wide, triangle packets), in packets of eight rays
// where they can share a walk: the same answers, bit for bit.
void trace_wide(const MeshTraceTree& tree, const std::vector<Ray>& rays, bool any,
                std::vector<Hit>& hits, bool* blocked, TraceCounters& total) {
    if (any)
        trace_any_packet(tree, rays.data(), int(rays.size()), blocked, total);
    else
        trace_closest_packet(tree, rays.data(), int(rays.size()), hits.data(), total);
}

int run_raycast(const RaycastArgs& a) {
    const BuildOptions options = a.tree.resolve();
    const TriangleMesh mesh = load_mesh(a.mesh);
    const std::vector<Ray> rays = load_rays(a.rays);
    const bool wide = a.walk == "wide";
    Stopwatch build_clock;
    Bvh bvh;
    MeshTraceTree tree;
    double refit_ms = 0;
    if (a.build_on.empty()) {
        bvh = build_bvh(mesh, options);
        if (wide) tree = make_trace_tree(bvh, mesh);
    } else {
        const TriangleMesh other = load_mesh(a.build_on);
        if (!other.same_topology(mesh))
            throw InputError("--build-on " + a.build_on + ": its faces differ from " + a.mesh +
                             "'s, so a tree built on it cannot be refit to it");
        bvh = build_bvh(other, options);
        if (wide) tree = make_trace_tree(bvh, other);
        Stopwatch refit_clock;
        if (wide)
            refit_mesh_tree(bvh, tree, mesh);
        else
            refit(bvh, mesh);
        refit_ms = refit_clock.ms();
    }
    const double build_ms = build_clock.ms() - refit_ms;

    std::vector<Hit> hits(rays.size());
    const auto blocked = std::make_unique<bool[]>(rays.size());
    TraceCounters total;
    Stopwatch trace_clock;
    if (wide)
        trace_wide(tree, rays, a.any, hits, blocked.get(), total);
    else
        trace_binary(bvh, mesh, rays, a.any, hits, blocked.get(), total);
    const double trace_ms = trace_clock.ms();
    for (size_t i = 0; i < rays.size(); ++i) {
        if (a.any)
            std::printf("%d\n", int(blocked[i]));
        else if (hits[i].found())
            std::printf("%u %.9g\n", hits[i].prim, hits[i].t);
        else
            std::printf("-1 inf\n");
    }
    if (!a.quiet) {
        const double n = double(std::max<size_t>(rays.size(), 1));
        std::fprintf(
            stderr,
            "%zu triangles, %zu rays: build %.2f ms (%s, leaf %d)%s, trace %.2f ms "
            "(%.3f Mrays/s, 1 thread, %s tree), %.1f box and %.1f triangle tests per ray\n",
            mesh.triangle_count(), rays.size(), build_ms, to_string(options.strategy),
            options.leaf_size,
            a.build_on.empty() ? "" : (", refit " + std::to_string(refit_ms) + " ms").c_str(),
            trace_ms, rays.size() / (trace_ms * 1e3), a.walk.c_str(), total.box_tests / n,
            total.tri_tests / n);
    }
    return 0;
}

}  // namespace

Action add_raycast(CLI::App& app) {
    auto args = std::make_shared<RaycastArgs>();
    CLI::App* cmd = app.add_subcommand("raycast", "trace rays from a file and print their hits");
    cmd->add_option("MESH", args->mesh, "mesh file (.ply .obj .off .stl)")->required();
    cmd->add_option("--rays", args->rays, "rays file: 'ox oy oz dx dy dz [tmax]' per line")
        ->required();
    cmd->add_option("--build-on", args->build_on,
                    "build on this mesh's positions, then refit to MESH before tracing");
    cmd->add_flag("--any", args->any, "any-hit (shadow) query: print 1 or 0 per ray");
    cmd->add_option("--walk", args->walk,
                    "the tree the rays walk: wide, the renderer's (8-wide, triangle packets, "
                    "rays in packets of 8), or binary, the tree the contract is stated on; both "
                    "print the same lines")
        ->check(CLI::IsMember({"wide", "binary"}))
        ->capture_default_str();
    cmd->add_flag("-q,--quiet", args->quiet, "no timing line on stderr");
    args->tree.add_to(*cmd);
    return [args] { return run_raycast(*args); };
}

}  // namespace dr::app
