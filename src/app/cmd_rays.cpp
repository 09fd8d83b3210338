// `deformray rays`: write a rays file aimed at a mesh, for demos, benchmarks and raycast tests.
#include <cstdio>
#include <numbers>
#include <random>

#include "app/commands.h"
#include "io/mesh_io.h"

namespace dr::app {

namespace {

struct RaysArgs {
    std::string mesh, out;
    uint32_t count = 1000;
    uint32_t seed = 1;
};

// Origins on a sphere around the mesh, aimed at random points of its bounding box, so that most
// rays hit and some graze or miss.
int run_rays(const RaysArgs& a) {
    const TriangleMesh mesh = load_mesh(a.mesh);
    const Aabb box = mesh.bounds();
    const glm::vec3 c = box.center();
    const float radius = glm::length(box.extent());
    std::mt19937 rng(a.seed);
    std::uniform_real_distribution<float> u01(0.f, 1.f);
    std::FILE* f = std::fopen(a.out.c_str(), "w");
    if (!f) throw InputError(a.out + ": cannot be opened for writing");
    std::fprintf(f, "# %u rays at %s (seed %u): ox oy oz dx dy dz\n", a.count, a.mesh.c_str(),
                 a.seed);
    for (uint32_t i = 0; i < a.count; ++i) {
        const float z = 2.f * u01(rng) - 1.f, phi = 2.f * std::numbers::pi_v<float> * u01(rng);
        const float s = std::sqrt(std::max(0.f, 1.f - z * z));
        const glm::vec3 o = c + radius * glm::vec3(s * std::cos(phi), s * std::sin(phi), z);
        const glm::vec3 target = box.min + glm::vec3(u01(rng), u01(rng), u01(rng)) * box.extent();
        const glm::vec3 d = glm::normalize(target - o);
        std::fprintf(f, "%.9g %.9g %.9g %.9g %.9g %.9g\n", o.x, o.y, o.z, d.x, d.y, d.z);
    }
    if (std::fclose(f) != 0) throw InputError(a.out + ": write failed");
    return 0;
}

}  // namespace

Action add_rays(CLI::App& app) {
    auto args = std::make_shared<RaysArgs>();
    CLI::App* cmd = app.add_subcommand("rays", "write a file of random rays aimed at a mesh");
    cmd->add_option("MESH", args->mesh, "mesh file")->required();
    cmd->add_option("-o,--output", args->out, "rays file to write")->required();
    cmd->add_option("-n,--count", args->count, "number of rays")
        ->capture_default_str()
        ->check(CLI::Range(1u, 100000000u));
    cmd->add_option("--seed", args->seed, "random seed")->capture_default_str();
    return [args] { return run_rays(*args); };
}

}  // namespace dr::app
