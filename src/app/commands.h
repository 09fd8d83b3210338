#pragma once
// Each subcommand registers its options on the CLI and returns the action to run once parsing
// has succeeded. Actions throw InputError for anything the user got wrong. The flags several
// commands share, and their parsing, are app/cli_flags.h.
#include <CLI/CLI.hpp>
#include <functional>

#include "app/cli_flags.h"
#include "io/movie.h"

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
Action add_movie(CLI::App& app);

// Encodes finished frames as `render --movie` and `movie` do, ffmpeg from check_movie; prints a
// summary unless quiet. Returns the exit status: 0, or 128 + the signal that interrupted it.
int encode_frames(const MovieSpec& spec, const std::string& ffmpeg, bool quiet);

}  // namespace dr::app
