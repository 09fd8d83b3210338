#pragma once
// Peak memory of one engine on one mesh, measured in a process of its own so that no engine sees
// another's pages: the comparison runs this program again (`deformray-bench embree --memory-child
// ENGINE ...`, embree_bench.cpp) and reads the child's report from its stdout.
//
// What is counted: the resident set above the point where the input exists (the mesh loaded and
// posed, the image buffers allocated, the engine's input buffers prepared, worker threads
// started), i.e. the engine's own geometry buffers, its tree and its build scratch.
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "bvh/build.h"
#include "bvh/bvh.h"
#include "geom/mesh.h"
#include "trace/mesh_trace_tree.h"

namespace dr::bench {

// The point memory is counted from. Free heap goes back to the system first (so that the engine
// cannot grow into pages the set-up freed but kept), then the kernel's peak (VmHWM) is reset to
// the resident set through /proc/self/clear_refs, so that the set-up's own peak does not hide the
// engine's.
class MemoryBaseline {
  public:
    MemoryBaseline();
    uint64_t bytes() const { return base_; }
    bool peak_reset() const { return reset_; }
    // The peak resident set since the baseline, above it (0 if below).
    uint64_t peak_above() const;
    // The resident set now, above the baseline.
    uint64_t held_above() const;

  private:
    uint64_t base_ = 0;
    bool reset_ = false;
};

struct MemoryComponent {
    std::string name;
    uint64_t bytes = 0;
    bool input = false;  // the engine's input (below the baseline), listed for scale
};

// deformray's structures by member, capacity() times element size: the one place that names
// the members, to follow the structures as they change.
std::vector<MemoryComponent> deformray_components(const TriangleMesh& mesh, const Bvh& bvh,
                                                  const MeshTraceTree& trace,
                                                  const BuildWorkspace& workspace);

// The peak and the resident set above the baseline after one step of the child's work.
struct MemoryPhase {
    std::string name;  // build | rays | refit | rebuild, in that order (refit: refitting engines)
    uint64_t peak_above = 0, held_above = 0;
};

struct MemoryReport {
    std::string engine;  // deformray | deformray-maintained | embree-medium | embree-refit | ...
    std::string label;   // how the tables name it
    uint64_t triangles = 0;
    uint64_t baseline = 0;  // the resident set at the baseline
    bool peak_reset = false;
    std::vector<MemoryPhase> phases;
    std::vector<MemoryComponent> components;          // deformray's, after the first build
    std::vector<MemoryComponent> components_rebuilt;  // the same after the rebuild

    uint64_t peak() const { return phases.empty() ? 0 : phases.back().peak_above; }
    const MemoryPhase* phase(const std::string& name) const;
    double per_triangle(uint64_t bytes) const {
        return triangles ? double(bytes) / double(triangles) : 0;
    }
};

// The child's report: one record per line, readable as it stands and parsed by parse_report.
void write_report(std::FILE* out, const MemoryReport& r);
// Throws std::runtime_error saying what is wrong when `text` is not a whole report of `engine`.
MemoryReport parse_report(const std::string& text, const std::string& engine);

// Runs this program (/proc/self/exe) with `args` and returns what it wrote to stdout; its
// stderr is this process's. Throws std::runtime_error on a failed start, a non-zero exit or a
// signal.
std::string run_self(const std::vector<std::string>& args);

// The table of peak bytes per triangle, a row per report, and deformray's ratio to the least
// Embree figure (reports[0] is deformray's; Embree's engines are named embree-*).
void print_memory_table(const std::string& workload, const std::vector<MemoryReport>& reports);
// deformray's components in bytes per triangle after the first build and after the rebuild,
// beside the measured figures.
void print_components(const MemoryReport& r);

}  // namespace dr::bench
