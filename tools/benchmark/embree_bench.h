#pragma once
// `deformray-bench embree`: deformray's tree against Embree 3 on deforming-mesh workloads
// (docs/performance.md). Embree is used here only, never by src/ or the renderer.
#include <string>

#include "bvh/build.h"

namespace CLI {
class App;
}

namespace dr::bench {

struct EmbreeArgs {
    std::string workload = "w1";
    std::string mesh = "assets/meshes/armadillo.off";
    int subdiv = -1;  // Loop steps; < 0: the workload's default
    int runs = 5;
    int threads = 0;  // 0: every core
    int frames = 20;
    int resolution = 512;
    std::string every = "5,10";  // the every:N policies deformray also runs
    // The renderer's policies that deformray's maintained tree runs (policy/policy.h).
    std::string policies =
        "refit,every:5,rotate,partial:1.5,every:1@lbvh,every:3@lbvh,temporal:8,auto";
    int rebuild_frames = 5;      // frames rebuild-every-frame is timed on (0: all)
    int trace_repeats = 3;       // passes over the last frame per run (throughput figures)
    BuildOptions options;        // deformray's builder (SAH by default)
    bool occluder_cache = true;  // deformray's shadow rays test the last blocking leaf first
    bool packets = true;         // deformray's primary rays walk in packets (trace/trace.h)
    // Embree's columns beside plain single rays (embree_bench.cpp: EmbreeMode).
    std::string embree_modes =
        "single,packet16,packet8,packet16+coherent,packet8+coherent,high,robust";
    std::string isa = "auto";  // both engines' instruction set; auto: Embree's best, --simd's
    // Peak memory per triangle, each engine in a child process of its own (memory.h).
    bool memory = true;        // a memory table per workload
    bool memory_only = false;  // the memory tables without the timed comparison
    std::string memory_mesh;   // triangle counts of procedural tori measured for memory alone
    std::string memory_policy = "auto";  // the MaintainedTree's in the memory table
    std::string memory_child;            // set in a child: the one engine it measures
    bool blur = false;  // the motion-blur comparison (blur_bench.h) instead of the deforming one
};

void add_embree_flags(CLI::App& app, EmbreeArgs& a);
int run_embree_bench(const EmbreeArgs& a);

}  // namespace dr::bench
