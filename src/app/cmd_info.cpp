// `deformray info`: what a mesh is and what tree it gets.
#include <cstdio>

#include "app/commands.h"
#include "base/stopwatch.h"
#include "bvh/mesh_bvh.h"
#include "bvh/metrics.h"
#include "io/mesh_io.h"

namespace dr::app {

namespace {

struct InfoArgs {
    std::string mesh;
    TreeFlags tree;
};

int run_info(const InfoArgs& a) {
    const BuildOptions options = a.tree.resolve();
    const TriangleMesh mesh = load_mesh(a.mesh);
    const Aabb box = mesh.bounds();
    Stopwatch clock;
    const Bvh bvh = build_bvh(mesh, options);
    const double build_ms = clock.ms();
    const TreeMetrics m = compute_metrics(bvh);
    std::printf("mesh        %s\n", a.mesh.c_str());
    std::printf("triangles   %zu\nvertices    %zu\n", mesh.triangle_count(), mesh.vertex_count());
    std::printf("bounds      [%g %g %g] .. [%g %g %g]\n", box.min.x, box.min.y, box.min.z,
                box.max.x, box.max.y, box.max.z);
    std::printf("tree        %s, leaf size %d, built in %.2f ms\n", to_string(options.strategy),
                options.leaf_size, build_ms);
    std::printf("nodes       %u (%u leaves, largest %u), depth %u\n", m.node_count, m.leaf_count,
                m.max_leaf_size, m.depth);
    std::printf("SAH cost    %.4f\nsum volume  %.6g\nsum area    %.6g\n", m.sah_cost,
                m.total_volume, m.total_area);
    return 0;
}

}  // namespace

Action add_info(CLI::App& app) {
    auto args = std::make_shared<InfoArgs>();
    CLI::App* cmd = app.add_subcommand("info", "print a mesh's size, bounds and tree metrics");
    cmd->add_option("MESH", args->mesh, "mesh file")->required();
    args->tree.add_to(*cmd);
    return [args] { return run_info(*args); };
}

}  // namespace dr::app
