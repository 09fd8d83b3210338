#pragma once
// The trace kernels of one instruction set, as a plain table of functions. Each table is compiled
// from the same generic code (trace/kernel/) in a translation unit of its own with its own
// compiler flags (kernels_sse2.cpp, kernels_avx2.cpp, kernels_avx512.cpp); set_trace_isa chooses
// one, and every trace reads the choice with one relaxed load. Callers use trace/trace.h.
#include <atomic>
#include <cstdint>

#include "geom/ray.h"
#include "trace/hit.h"
#include "trace/mesh_trace_tree.h"
#include "trace/motion_trace_tree.h"
#include "trace/simd_isa.h"

namespace dr {

// Rays that walk together: a camera's neighbouring pixels, or their shadow rays towards a light.
inline constexpr int kRaysPerPacket = 8;

struct TraceKernels {
    SimdIsa isa;
    // The closest triangle hit of `tree` within best.t that is closer(t, inst, prim) than `best`,
    // kept in `best` with where it lies in `at`; best.t on entry bounds the ray.
    void (*closest)(const MeshTraceTree& tree, const Ray& ray, uint32_t inst, SceneHit& best,
                    HitLane& at, TraceCounters& counters);
    // Whether any triangle blocks the ray within ray.tmax. With a cache, its leaf is tested
    // first, and the cache is left holding the leaf that blocked (or empty).
    bool (*any)(const MeshTraceTree& tree, const Ray& ray, TraceCounters& counters,
                OccluderCache* cache);
    // `closest` for rays[0, n), n <= kRaysPerPacket, with counters[i] ray i's: the rays walk
    // together where the instruction set and the rays allow, else one by one. Returns how many
    // walked together (n or 0).
    int (*closest_packet)(const MeshTraceTree& tree, const Ray* rays, int n, uint32_t inst,
                          SceneHit* best, HitLane* at, TraceCounters* counters);
    // `any` for rays[0, n), n <= kRaysPerPacket; the cache is left as the rays one after another
    // would leave it. Returns how many walked together (n or 0).
    int (*any_packet)(const MeshTraceTree& tree, const Ray* rays, int n, bool* blocked,
                      TraceCounters* counters, OccluderCache* cache);
    // `closest` and `any` of a ray at `time` in [0, 1] across the shutter (geom/motion_time.h),
    // against the triangles interpolated to that time; HitLane points at the hit's packet at its
    // segment's first step (the next step's is the packet after it).
    void (*closest_at)(const MotionTraceTree& tree, const Ray& ray, float time, uint32_t inst,
                       SceneHit& best, HitLane& at, TraceCounters& counters);
    bool (*any_at)(const MotionTraceTree& tree, const Ray& ray, float time,
                   TraceCounters& counters);
    // Rays with their own times; returns how many walked together (n or 0).
    int (*closest_packet_at)(const MotionTraceTree& tree, const Ray* rays, const float* times,
                             int n, uint32_t inst, SceneHit* best, HitLane* at,
                             TraceCounters* counters);
    int (*any_packet_at)(const MotionTraceTree& tree, const Ray* rays, const float* times, int n,
                         bool* blocked, TraceCounters* counters);
};

extern const TraceKernels kSse2Kernels;
extern const TraceKernels kAvx2Kernels;
extern const TraceKernels kAvx512Kernels;

namespace detail {
extern std::atomic<const TraceKernels*> g_kernels;
}

// The kernels in use.
inline const TraceKernels& kernels() {
    return *detail::g_kernels.load(std::memory_order_relaxed);
}

}  // namespace dr
