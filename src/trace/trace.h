#pragma once
// Tracing a mesh's trace tree: closest hit and any hit, one ray at a time or kRaysPerPacket
// coherent rays at a time, through the kernels chosen for this CPU (trace/kernels.h). Every form
// gives, ray by ray, the same answer as the scalar walk of the binary tree and as brute force
// over the triangles, bit for bit; only the work differs.
#include <algorithm>
#include <glm/glm.hpp>
#include <limits>

#include "geom/motion_time.h"
#include "geom/ray.h"
#include "trace/hit.h"
#include "trace/kernels.h"
#include "trace/mesh_trace_tree.h"
#include "trace/motion_trace_tree.h"

namespace dr {

// A closest hit once its walk is done: a miss's t becomes +inf, and a hit gives its triangle's
// geometric_normal (object space) when `normal` is not null.
inline Hit finish_closest(const SceneHit& h, const HitLane& at, glm::vec3* normal) {
    if (!h.found()) return Hit{};
    if (normal) *normal = at.packet->geometric_normal(at.lane);
    return {h.t, h.prim, h.u, h.v};
}

// The closest hit within ray.tmax. With `normal`, a hit also gives its triangle's geometric
// normal, from the packet the walk has just read, as Embree's RTCHit gives Ng.
inline Hit trace_closest(const MeshTraceTree& tree, const Ray& ray, TraceCounters& counters,
                         glm::vec3* normal = nullptr) {
    SceneHit best;
    best.t = ray.tmax;
    HitLane at;
    kernels().closest(tree, ray, 0, best, at, counters);
    return finish_closest(best, at, normal);
}

// Whether any triangle blocks the ray within ray.tmax; with a cache, see OccluderCache.
inline bool trace_any(const MeshTraceTree& tree, const Ray& ray, TraceCounters& counters,
                      OccluderCache* cache = nullptr) {
    return kernels().any(tree, ray, counters, cache);
}

// trace_closest for rays[0, n), kRaysPerPacket at a time: hits[i] is what
// trace_closest(tree, rays[i], normals + i) returns (normals may be null). Returns how many rays
// walked in packets.
inline int trace_closest_packet(const MeshTraceTree& tree, const Ray* rays, int n, Hit* hits,
                                TraceCounters& counters, glm::vec3* normals = nullptr) {
    int together = 0;
    for (int at = 0; at < n; at += kRaysPerPacket) {
        const int m = std::min(kRaysPerPacket, n - at);
        SceneHit best[kRaysPerPacket];
        HitLane where[kRaysPerPacket];
        TraceCounters work[kRaysPerPacket];
        for (int i = 0; i < m; ++i) best[i].t = rays[at + i].tmax;
        together += kernels().closest_packet(tree, rays + at, m, 0, best, where, work);
        for (int i = 0; i < m; ++i) {
            counters += work[i];
            hits[at + i] = finish_closest(best[i], where[i], normals ? normals + at + i : nullptr);
        }
    }
    return together;
}

// trace_any for rays[0, n), kRaysPerPacket at a time: blocked[i] is what trace_any(tree, rays[i])
// returns; a cache is left as the rays one after another would leave it. Returns how many rays
// walked in packets.
inline int trace_any_packet(const MeshTraceTree& tree, const Ray* rays, int n, bool* blocked,
                            TraceCounters& counters, OccluderCache* cache = nullptr) {
    int together = 0;
    for (int at = 0; at < n; at += kRaysPerPacket) {
        const int m = std::min(kRaysPerPacket, n - at);
        TraceCounters work[kRaysPerPacket];
        together += kernels().any_packet(tree, rays + at, m, blocked + at, work, cache);
        for (int i = 0; i < m; ++i) counters += work[i];
    }
    return together;
}

// The geometric normal of a motion tree's hit at `time`: cross(p1 - p0, p2 - p0) of its vertices
// lerp_step'd to that time, the vertices the hit was found on.
inline glm::vec3 motion_normal(const MotionTraceTree& tree, const HitLane& at, float time) {
    const float f = step_time(time, tree.steps).f;
    const TrianglePacket &a = at.packet[0], &b = at.packet[1];
    const glm::vec3 p0 = lerp_step(a.vertex(0, at.lane), b.vertex(0, at.lane), f);
    const glm::vec3 p1 = lerp_step(a.vertex(1, at.lane), b.vertex(1, at.lane), f);
    const glm::vec3 p2 = lerp_step(a.vertex(2, at.lane), b.vertex(2, at.lane), f);
    return glm::cross(p1 - p0, p2 - p0);
}

inline Hit finish_closest_at(const MotionTraceTree& tree, const SceneHit& h, const HitLane& at,
                             float time, glm::vec3* normal) {
    if (!h.found()) return Hit{};
    if (normal) *normal = motion_normal(tree, at, time);
    return {h.t, h.prim, h.u, h.v};
}

// The closest hit within ray.tmax of the ray at `time` in [0, 1] across the shutter, against the
// triangles with their vertices lerp_step'd to that time; `normal` as trace_closest's, at that
// time.
inline Hit trace_closest_at(const MotionTraceTree& tree, const Ray& ray, float time,
                            TraceCounters& counters, glm::vec3* normal = nullptr) {
    SceneHit best;
    best.t = ray.tmax;
    HitLane at;
    kernels().closest_at(tree, ray, time, 0, best, at, counters);
    return finish_closest_at(tree, best, at, time, normal);
}

// Whether any triangle at `time` blocks the ray within ray.tmax.
inline bool trace_any_at(const MotionTraceTree& tree, const Ray& ray, float time,
                         TraceCounters& counters) {
    return kernels().any_at(tree, ray, time, counters);
}

// trace_closest_at for rays[0, n), ray i at times[i]. Returns how many rays walked in packets.
inline int trace_closest_packet_at(const MotionTraceTree& tree, const Ray* rays, const float* times,
                                   int n, Hit* hits, TraceCounters& counters,
                                   glm::vec3* normals = nullptr) {
    int together = 0;
    for (int at = 0; at < n; at += kRaysPerPacket) {
        const int m = std::min(kRaysPerPacket, n - at);
        SceneHit best[kRaysPerPacket];
        HitLane where[kRaysPerPacket];
        TraceCounters work[kRaysPerPacket];
        for (int i = 0; i < m; ++i) best[i].t = rays[at + i].tmax;
        together +=
            kernels().closest_packet_at(tree, rays + at, times + at, m, 0, best, where, work);
        for (int i = 0; i < m; ++i) {
            counters += work[i];
            hits[at + i] = finish_closest_at(tree, best[i], where[i], times[at + i],
                                             normals ? normals + at + i : nullptr);
        }
    }
    return together;
}

// trace_any_at for rays[0, n), ray i at times[i]. Returns how many rays walked in packets.
inline int trace_any_packet_at(const MotionTraceTree& tree, const Ray* rays, const float* times,
                               int n, bool* blocked, TraceCounters& counters) {
    int together = 0;
    for (int at = 0; at < n; at += kRaysPerPacket) {
        const int m = std::min(kRaysPerPacket, n - at);
        TraceCounters work[kRaysPerPacket];
        together += kernels().any_packet_at(tree, rays + at, times + at, m, blocked + at, work);
        for (int i = 0; i < m; ++i) counters += work[i];
    }
    return together;
}

}  // namespace dr
