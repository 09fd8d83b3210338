#pragma once
// Kernel-private: the functions of a TraceKernels table, written once over an instruction set's
// traits and instantiated by each kernels_*.cpp in its own translation unit, with its own
// compiler flags. The traits (Isa) give:
// - kIsa, the instruction set;
// - Box, the lanes a node's slots are tested in, and Tri, the lanes of a leaf's packet test;
// - closest_together and any_together, which walk up to kRaysPerPacket rays together and return
//   false (having traced nothing) where they cannot (packet_walk.h's PacketWalks, or none);
// - optionally push, which stores a node's slots on any hit's stack at once (walk.h).
#include <cstdint>

#include "bvh/traverse.h"
#include "geom/triangle.h"
#include "trace/hit.h"
#include "trace/kernel/motion_walk.h"
#include "trace/kernel/triangle_filter.h"
#include "trace/kernel/walk.h"
#include "trace/kernels.h"

namespace dr::kernel {
namespace {

template <class Isa>
void closest(const MeshTraceTree& tree, const Ray& ray, uint32_t inst, SceneHit& best, HitLane& at,
             TraceCounters& counters) {
    using Tri = typename Isa::Tri;
    const BoxRay br(ray);
    float root_entry;
    if (!enter_root(tree, br, best.t, root_entry, counters)) return;
    const ShearedRay sr(ray);
    const PacketRay<Tri> pr(sr);
    uint64_t tris = 0;
    // Every triangle of the leaf that the packet test keeps, by the scalar test.
    auto test_leaf = [&](uint32_t first, uint32_t count) __attribute__((always_inline)) {
        tris += count;
        for_candidates<PacketFilter::line>(tree, pr, first, count,
                                           [&](const TrianglePacket& p, int lane) {
                                               TriangleHit th;
                                               if (intersect_lane(sr, p, lane, best.t, th))
                                                   take_closer(inst, p, lane, th, best, at);
                                               return false;
                                           });
    };
    walk_closest<Isa>(tree, br, root_entry, best.t, test_leaf, counters);
    counters.tri_tests += tris;
}

// Counts the triangles of a leaf up to the one that blocks, as the scalar walk does.
template <class Isa>
bool any(const MeshTraceTree& tree, const Ray& ray, TraceCounters& counters, OccluderCache* cache) {
    using Tri = typename Isa::Tri;
    const BoxRay br(ray);
    float root_entry;
    if (!enter_root(tree, br, ray.tmax, root_entry, counters)) return false;
    const ShearedRay sr(ray);
    const PacketRay<Tri> pr(sr);
    uint64_t tris = 0;
    bool blocked = false;
    // Whether a leaf's triangles block the ray, remembered in the cache.
    auto test_leaf = [&](uint32_t first, uint32_t flagged) __attribute__((always_inline)) {
        const uint32_t count = flagged & ~kEntersAhead;
        uint32_t at = count;
        auto on_lane = [&](const TrianglePacket& p, int lane) {
            TriangleHit th;
            if (!intersect_lane(sr, p, lane, ray.tmax, th)) return false;
            at = uint32_t(&p - &tree.packets[first]) * kPacketLanes + uint32_t(lane) + 1;
            return true;
        };
        // A leaf entered beyond the origin has no triangle behind it to drop, and skipping that
        // part of the test cannot change an answer.
        if (flagged & kEntersAhead)
            blocked = for_candidates<PacketFilter::line>(tree, pr, first, count, on_lane);
        else
            blocked =
                for_candidates<PacketFilter::line_and_behind>(tree, pr, first, count, on_lane);
        tris += at;
        if (blocked && cache) *cache = {tree.id, first, count};
        return blocked;
    };
    SlotRef first_leaf{0, 0};
    if (cache && cache->tree == tree.id && tree.id != 0) first_leaf = {cache->first, cache->count};
    walk_any<Isa>(tree, br, ray.tmax, test_leaf, counters, first_leaf);
    if (!blocked && cache) cache->tree = 0;  // a free ray: its neighbours are likely free too
    counters.tri_tests += tris;
    return blocked;
}

template <class Isa>
int closest_packet(const MeshTraceTree& tree, const Ray* rays, int n, uint32_t inst, SceneHit* best,
                   HitLane* at, TraceCounters* counters) {
    if (n > 1 && !tree.empty() && Isa::closest_together(tree, rays, n, inst, best, at, counters))
        return n;
    for (int i = 0; i < n; ++i) closest<Isa>(tree, rays[i], inst, best[i], at[i], counters[i]);
    return 0;
}

template <class Isa>
int any_packet(const MeshTraceTree& tree, const Ray* rays, int n, bool* blocked,
               TraceCounters* counters, OccluderCache* cache) {
    if (n > 1 && !tree.empty() && Isa::any_together(tree, rays, n, blocked, counters, cache))
        return n;
    for (int i = 0; i < n; ++i) blocked[i] = any<Isa>(tree, rays[i], counters[i], cache);
    return 0;
}

template <class Isa>
constexpr TraceKernels kernels_of() {
    return {Isa::kIsa,
            &closest<Isa>,
            &any<Isa>,
            &closest_packet<Isa>,
            &any_packet<Isa>,
            &motion_closest<Isa>,
            &motion_any<Isa>,
            &motion_closest_packet<Isa>,
            &motion_any_packet<Isa>};
}

}  // namespace
}  // namespace dr::kernel
