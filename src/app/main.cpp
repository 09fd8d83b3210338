// deformray's command line. Exit status (README, "Exit status"): 0 success, 1 an internal
// failure, 2 bad input (a flag, a file or its contents), 3 a sweep's policies disagree, 4 output
// could not be written (a full disk), 5 `verify` found frames missing or incomplete, 130 / 143
// interrupted by SIGINT / SIGTERM. One line on stderr says what and where.
#include <cstdio>
#include <map>
#include <stdexcept>
#include <string>

#include "app/commands.h"
#include "geom/mesh.h"
#include "io/file_checks.h"
#include "io/image_module_load.h"
#include "trace/simd_isa.h"

int main(int argc, char** argv) {
    CLI::App app{"deformray: ray tracing of deforming triangle meshes with refit AABB trees"};
    app.footer(
        "Exit status: 0 success; 1 internal error; 2 bad input (a flag, a file or its contents); "
        "3 sweep: policies disagree on an image; 4 output could not be written (disk full); 5 "
        "verify, movie: frames missing or "
        "incomplete; "
        "130 / 143 interrupted by SIGINT / SIGTERM (rerun with --resume).");
    app.require_subcommand(1);
    // Any subcommand takes it: `deformray render --simd sse2 ...`.
    app.fallthrough();
    std::string simd = "auto";
    app.add_option("--simd", simd,
                   "instruction set of ray traversal: auto (the best this CPU runs), sse2, "
                   "avx2 or avx512; every choice gives the same images")
        ->check(CLI::IsMember(dr::simd_isa_names()))
        ->capture_default_str();
    std::map<CLI::App*, dr::app::Action> actions;
    auto add = [&](dr::app::Action (*reg)(CLI::App&)) {
        const size_t before = app.get_subcommands({}).size();
        dr::app::Action action = reg(app);
        actions[app.get_subcommands({})[before]] = std::move(action);
    };
    add(dr::app::add_render);
    add(dr::app::add_sweep);
    add(dr::app::add_bake);
    add(dr::app::add_raycast);
    add(dr::app::add_rays);
    add(dr::app::add_info);
    add(dr::app::add_plan);
    add(dr::app::add_verify);
    add(dr::app::add_movie);
    try {
        app.parse(argc, argv);
    } catch (const CLI::CallForHelp& e) {
        return app.exit(e);
    } catch (const CLI::CallForAllHelp& e) {
        return app.exit(e);
    } catch (const CLI::ParseError& e) {
        std::fprintf(stderr, "deformray: %s (see deformray --help)\n",
                     dr::terminal_safe(e.what()).c_str());
        return 2;
    }
    try {
        dr::set_trace_isa(*dr::parse_simd_isa(simd));
    } catch (const std::invalid_argument& e) {
        std::fprintf(stderr, "deformray: --simd %s: %s\n", dr::terminal_safe(simd).c_str(),
                     dr::terminal_safe(e.what()).c_str());
        return 2;
    }
    try {
        for (auto& [cmd, action] : actions)
            if (cmd->parsed()) return action();
        return 2;
    } catch (const dr::InputError& e) {
        std::fprintf(stderr, "deformray: %s\n", dr::terminal_safe(e.what()).c_str());
        return 2;
    } catch (const dr::OutputError& e) {
        std::fprintf(stderr, "deformray: %s\n", dr::terminal_safe(e.what()).c_str());
        return 4;
    } catch (const dr::ModuleError& e) {
        std::fprintf(stderr, "deformray: %s\n", dr::terminal_safe(e.what()).c_str());
        return 1;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "deformray: internal error: %s\n",
                     dr::terminal_safe(e.what()).c_str());
        return 1;
    }
}
