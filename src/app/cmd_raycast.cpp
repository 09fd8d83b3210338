// `deformray raycast`: trace rays from a file against one mesh and print one line per ray, for
// checking the tree from outside the program (and, with --build-on, a refit tree against a fresh
// one).
#include <cstdio>

#include "app/commands.h"
#include "base/stopwatch.h"
#include "bvh/mesh_bvh.h"
#include "io/mesh_io.h"
#include "io/rays_file.h"

namespace dr::app {

namespace {

struct RaycastArgs {
    std::string mesh, rays, build_on;
    bool any = false, quiet = false;
    TreeFlags tree;
};

int run_raycast(const RaycastArgs& a) {
    const BuildOptions options = a.tree.resolve();
    const TriangleMesh mesh = load_mesh(a.mesh);
    const std::vector<Ray> rays = load_rays(a.rays);
    Stopwatch build_clock;
    Bvh bvh;
    double refit_ms = 0;
    if (a.build_on.empty()) {
        bvh = build_bvh(mesh, options);
    } else {
        const TriangleMesh other = load_mesh(a.build_on);
        if (!other.same_topology(mesh))
            throw InputError("--build-on " + a.build_on + ": its faces differ from " + a.mesh +
                             "'s, so a tree built on it cannot be refit to it");
        bvh = build_bvh(other, options);
        Stopwatch refit_clock;
        refit(bvh, mesh);
        refit_ms = refit_clock.ms();
    }
    const double build_ms = build_clock.ms() - refit_ms;

    std::vector<Hit> hits(rays.size());
    std::vector<uint8_t> blocked(rays.size());
    TraceCounters total;
    Stopwatch trace_clock;
    for (size_t i = 0; i < rays.size(); ++i) {
        if (a.any)
            blocked[i] = trace_any(bvh, mesh, rays[i], total);
        else
            hits[i] = trace_closest(bvh, mesh, rays[i], total);
    }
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
            "(%.3f Mrays/s, 1 thread), %.1f box and %.1f triangle tests per ray\n",
            mesh.triangle_count(), rays.size(), build_ms, to_string(options.strategy),
            options.leaf_size,
            a.build_on.empty() ? "" : (", refit " + std::to_string(refit_ms) + " ms").c_str(),
            trace_ms, rays.size() / (trace_ms * 1e3), total.box_tests / n, total.tri_tests / n);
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
    cmd->add_flag("-q,--quiet", args->quiet, "no timing line on stderr");
    args->tree.add_to(*cmd);
    return [args] { return run_raycast(*args); };
}

}  // namespace dr::app
