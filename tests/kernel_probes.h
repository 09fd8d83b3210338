#pragma once
// The trace kernels' internals, one table per instruction set, each compiled in a translation
// unit of its own with that set's flags (kernel_probes_*.cpp), as the kernels are: for the tests
// that look inside a kernel, at what no answer shows (a filter that keeps too much, a mark that
// is wrong, a frustum that admits too little).
#include <cstdint>

#include "geom/ray.h"
#include "geom/triangle.h"
#include "trace/mesh_trace_tree.h"
#include "trace/simd_isa.h"
#include "trace/wide_bvh.h"

namespace drtest {

// A leaf as any hit's walk hands it to the leaf test.
struct LeafVisit {
    uint32_t first, count;
    bool entered_ahead;  // marked as entered beyond tmin
    bool operator==(const LeafVisit&) const = default;
};

struct KernelProbes {
    dr::SimdIsa isa;
    // The slots of `node` that the ray enters within ray.tmax; *ahead gets those it enters
    // beyond tmin.
    int (*node_slots)(const dr::WideNode& node, const dr::Ray& ray, int* ahead);
    // The leaves any hit's walk visits, never blocked, in order: up to `max` into `out`; returns
    // how many there were.
    int (*any_hit_leaves)(const dr::MeshTraceTree& tree, const dr::Ray& ray, LeafVisit* out,
                          int max);
    // The lanes of a leaf of `count` triangles from packets[0] on that the packet test keeps,
    // stepping through it as the walks do; `behind` also drops those provably behind the origin.
    int (*kept_lanes)(const dr::TrianglePacket* packets, uint32_t count, const dr::ShearedRay& ray,
                      bool behind);
    // The slots of `node` that the packet test of rays[0, 8) against their bounds admits; false
    // when the rays cannot share a walk. Null where the set walks no packets.
    bool (*frustum_slots)(const dr::MeshTraceTree& tree, const dr::Ray* rays,
                          const dr::WideNode& node, int* slots);
};

extern const KernelProbes kSse2Probes, kAvx2Probes, kAvx512Probes;

}  // namespace drtest
