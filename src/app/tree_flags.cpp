#include "app/commands.h"
#include "geom/mesh.h"

namespace dr::app {

void TreeFlags::add_to(CLI::App& cmd) {
    cmd.add_option("--builder", builder, "tree builder: midpoint or sah")->capture_default_str();
    cmd.add_option("--leaf-size", options.leaf_size, "most triangles per leaf (1-255)")
        ->capture_default_str();
    cmd.add_option("--bins", options.sah_bins,
                   "SAH bins per axis (2-256; 10 = the seed's 9 planes)")
        ->capture_default_str();
}

BuildOptions TreeFlags::resolve() const {
    BuildOptions o = options;
    try {
        o.strategy = parse_split_strategy(builder);
        check_build_options(o);
    } catch (const InputError& e) {
        throw InputError(std::string("--builder/--leaf-size/--bins: ") + e.what());
    }
    return o;
}

}  // namespace dr::app
