#pragma once
// Each subcommand registers its options on the CLI and returns the action to run once parsing
// has succeeded. Actions throw InputError for anything the user got wrong.
#include <CLI/CLI.hpp>
#include <functional>

#include "bvh/build.h"

namespace dr::app {

using Action = std::function<int()>;

// --builder, --leaf-size and --bins, shared by every command that builds a tree.
struct TreeFlags {
    std::string builder = to_string(BuildOptions{}.strategy);
    BuildOptions options;
    void add_to(CLI::App& cmd);
    BuildOptions resolve() const;  // throws InputError naming the flag
};

Action add_raycast(CLI::App& app);
Action add_rays(CLI::App& app);
Action add_info(CLI::App& app);
Action add_render(CLI::App& app);
Action add_bake(CLI::App& app);
Action add_sweep(CLI::App& app);
Action add_verify(CLI::App& app);
Action add_plan(CLI::App& app);

}  // namespace dr::app
