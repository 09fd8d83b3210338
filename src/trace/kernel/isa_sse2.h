#pragma once
// Kernel-private: the traits (entry_points.h) of the kernels in SSE2, the baseline every x86-64 CPU
// runs: nodes and triangles four lanes at a time, and packets of rays walked one ray at a time (a
// packet walk needs eight lanes).
#include "trace/kernel/lanes_sse.h"

#include "trace/kernels.h"

namespace dr::kernel {
namespace {

struct Sse2 {
    static constexpr SimdIsa kIsa = SimdIsa::sse2;
    using Box = SseLanes;
    using Tri = SseLanes;
    static bool closest_together(const MeshTraceTree&, const Ray*, int, uint32_t, SceneHit*,
                                 HitLane*, TraceCounters*) {
        return false;
    }
    static bool any_together(const MeshTraceTree&, const Ray*, int, bool*, TraceCounters*,
                             OccluderCache*) {
        return false;
    }
};

}  // namespace
}  // namespace dr::kernel
