#pragma once
// Each subcommand registers its options on the CLI and returns the action to run once parsing
// has succeeded. Actions throw InputError for anything the user got wrong. The flags several
// commands share, and their parsing, are app/cli_flags.h.
#include <CLI/CLI.hpp>
#include <functional>

#include "app/cli_flags.h"

namespace dr::app {

using Action = std::function<int()>;

Action add_raycast(CLI::App& app);
Action add_rays(CLI::App& app);
Action add_info(CLI::App& app);
Action add_render(CLI::App& app);
Action add_bake(CLI::App& app);
Action add_sweep(CLI::App& app);
Action add_verify(CLI::App& app);
Action add_plan(CLI::App& app);

}  // namespace dr::app
