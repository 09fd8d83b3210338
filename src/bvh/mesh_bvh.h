#pragma once
// A mesh's triangles as the primitives of a tree: build, refit and trace over current positions.
#include <vector>

#include "bvh/build.h"
#include "bvh/refit.h"
#include "bvh/traverse.h"
#include "bvh/wide.h"
#include "geom/mesh.h"
#include "geom/triangle.h"
#include "geom/triangle_packet.h"

namespace dr {

// Canonical boxes of every triangle at its current positions, computed in parallel.
std::vector<Aabb> triangle_boxes(const TriangleMesh& mesh);

inline Bvh build_bvh(const TriangleMesh& mesh, const BuildOptions& options = {}) {
    return build_bvh(triangle_boxes(mesh), options);
}

// The same tree, built into `bvh` with its storage and the workspace's reused: what a tree
// rebuilt every frame should call.
void rebuild_bvh(Bvh& bvh, const TriangleMesh& mesh, const BuildOptions& options,
                 BuildWorkspace& workspace);

inline Aabb mesh_prims_bounds(const TriangleMesh& mesh, std::span<const uint32_t> prims) {
    Aabb box;
    for (uint32_t p : prims) box.grow(mesh.triangle_bounds(p));
    return box;
}

inline void refit(Bvh& bvh, const TriangleMesh& mesh) {
    refit_with_leaf_bounds(bvh, [&](std::span<const uint32_t> prims, size_t) {
        return mesh_prims_bounds(mesh, prims);
    });
}

// A mesh's triangles as the primitives of a tree built over them.
inline Hit trace_closest(const Bvh& bvh, const TriangleMesh& mesh, const Ray& ray,
                         TraceCounters& counters) {
    const ShearedRay sr(ray);
    Hit best;
    best.t = ray.tmax;
    closest_hit(
        bvh, ray, best,
        [&](uint32_t p, Hit& h) {
            const glm::uvec3 t = mesh.indices[p];
            TriangleHit th;
            if (intersect_triangle(sr, mesh.current[t.x], mesh.current[t.y], mesh.current[t.z], h.t,
                                   th) &&
                closer(th.t, p, h))
                h = {th.t, p, th.u, th.v};
        },
        counters);
    if (!best.found()) best.t = std::numeric_limits<float>::infinity();
    return best;
}

inline bool trace_any(const Bvh& bvh, const TriangleMesh& mesh, const Ray& ray,
                      TraceCounters& counters) {
    const ShearedRay sr(ray);
    return any_hit(
        bvh, ray,
        [&](uint32_t p) {
            const glm::uvec3 t = mesh.indices[p];
            TriangleHit th;
            return intersect_triangle(sr, mesh.current[t.x], mesh.current[t.y], mesh.current[t.z],
                                      ray.tmax, th);
        },
        counters);
}

// What rays walk: the wide tree of a mesh's binary tree, with each leaf's triangles copied into
// packets of eight (their current vertices and ids, in leaf order), so that a leaf is one or two
// runs of memory tested a packet (AVX2) or half a packet (SSE2) at a time rather than scattered
// vertices through the index array. A wide leaf slot's `first` is its first packet; its count is
// still its triangles.
struct MeshTraceTree {
    WideBvh wide;
    std::vector<TrianglePacket> packets;
    // mesh.indices[bvh.prims[i]]: a refit reads each leaf's triangles in order, rather than
    // scattered across the mesh's index array (the refit's main cost, in cache misses).
    std::vector<glm::uvec3> leaf_tris;
    // New for every make or remake, never 0 once made (a refit keeps it: it keeps the leaves).
    uint64_t id = 0;

    bool empty() const { return wide.empty(); }
};

// The leaf that blocked the last shadow ray of a run of neighbouring ones, for any_hit to test
// before it walks from the root: neighbouring shadow rays tend to be blocked by the same leaf.
// Testing some of the tree's own triangles first cannot change the answer, only the work, so an
// entry that no longer blocks merely costs its test; the tree id keeps a leaf of one tree from
// being read in another, whose packets are laid out differently. Keep one per run of coherent
// rays (a light and a span of pixels), and start each run empty where the work counted per ray
// must not depend on what ran before. W1 frame 19, one thread, side by side: shadow rays
// 10.5-10.9 -> 10.0-10.3 ms.
struct OccluderCache {
    uint64_t tree = 0;  // MeshTraceTree::id of the leaf below; 0: empty
    uint32_t first = 0, count = 0;
};

// After a build of `bvh` over `mesh`: collapse it and gather the triangles.
MeshTraceTree make_trace_tree(const Bvh& bvh, const TriangleMesh& mesh);
// The same into `tree`, reusing its storage (for rebuilds during an animation).
void remake_trace_tree(MeshTraceTree& tree, const Bvh& bvh, const TriangleMesh& mesh);
// refit(bvh, mesh) with its trace tree (made from this bvh) in the same pass: each leaf gathers
// its triangles' vertices into its packets and bounds those, and each new box also goes to its
// wide slot. One pass over the mesh and the nodes rather than three.
void refit_mesh_tree(Bvh& bvh, MeshTraceTree& tree, const TriangleMesh& mesh);

namespace detail {

// The lanes in use of a leaf of `count` triangles from its lane k on, up to `lanes`.
inline int valid_lanes(uint32_t k, uint32_t count, int lanes) {
    const uint32_t left = count - k;
    return left >= uint32_t(lanes) ? (1 << lanes) - 1 : (1 << left) - 1;
}

// on_lane(packet, lane) for every lane of the leaf's packets that may be hit, in leaf order;
// stops when it returns true. Returns whether it did. Lanes is the walk's (SseLanes or AvxLanes,
// see wide.h): the triangles are tested Lanes::kLanes at a time.
template <PacketFilter Filter, class Lanes, class OnLane>
[[gnu::always_inline]] inline bool for_candidates(const MeshTraceTree& tree,
                                                  const PacketRay<Lanes>& pr, uint32_t first,
                                                  uint32_t count, OnLane&& on_lane) {
    constexpr int step = Lanes::kLanes;
    for (uint32_t k = 0; k < count; k += step) {
        const TrianglePacket* p = &tree.packets[first + k / kPacketLanes];
        const int from = int(k % kPacketLanes);
        const int valid = valid_lanes(k, count, step);
        const auto rows = Lanes::rows(p, from, count - k);
        for (int m = candidate_lanes<Filter, Lanes>(rows, pr, valid); m != 0; m &= m - 1) {
            const int lane = from + __builtin_ctz(unsigned(m));  // past 7 in the next packet
            if (on_lane(p[lane / kPacketLanes], lane % kPacketLanes)) return true;
        }
    }
    return false;
}

// The address of a leaf slot's packets, for the walks to ask for (prefetch_slot). An integer,
// since the walks form it for node slots too and then choose.
inline auto leaf_memory_of(const MeshTraceTree& tree) {
    return [packets = uintptr_t(tree.packets.data())](uint32_t first)
        __attribute__((always_inline)) {
        return packets + uintptr_t(first) * sizeof(TrianglePacket);
    };
}

}  // namespace detail

// closest_hit of traverse.h on a trace tree. take(packet, lane, triangle_hit, best) is offered
// every triangle hit within best.t (triangle packet.prim[lane]) and keeps it if it is closer; the
// walk then culls by best.t.
template <class HitT, class Take>
void closest_hit(const MeshTraceTree& tree, const Ray& ray, HitT& best, Take&& take,
                 TraceCounters& counters) {
    const BoxRay br(ray);
    float root_entry;
    if (!detail::enter_root(tree.wide, br, best.t, root_entry, counters)) return;
    const ShearedRay sr(ray);
    uint64_t tris = 0;
    detail::walk<detail::Query::closest>(
        tree.wide, br, root_entry, best.t,
        [&]<class Lanes>(Lanes) __attribute__((always_inline)) {
            return [&, pr = PacketRay<Lanes>(sr) ](uint32_t first, uint32_t count)
                __attribute__((always_inline)) {
                tris += count;
                return detail::for_candidates<PacketFilter::line>(
                    tree, pr, first, count, [&](const TrianglePacket& p, int lane) {
                        TriangleHit th;
                        if (intersect_lane(sr, p, lane, best.t, th)) take(p, lane, th, best);
                        return false;
                    });
            };
        },
        detail::leaf_memory_of(tree), counters);
    counters.tri_tests += tris;
}

// any_hit of traverse.h on a trace tree: whether any triangle is hit within ray.tmax. Counts the
// triangles of a leaf up to the one that blocks, as the scalar walk does. With a cache, its leaf
// is tested first, and the cache is left holding the leaf that blocked (or empty).
inline bool any_hit(const MeshTraceTree& tree, const Ray& ray, TraceCounters& counters,
                    OccluderCache* cache = nullptr) {
    const BoxRay br(ray);
    float root_entry;
    if (!detail::enter_root(tree.wide, br, ray.tmax, root_entry, counters)) return false;
    const ShearedRay sr(ray);
    uint64_t tris = 0;
    bool blocked = false;
    // The ray's leaf test in `Lanes`: whether a leaf's triangles block it, remembered in the cache.
    auto leaf_test = [&]<class Lanes>(Lanes) __attribute__((always_inline)) {
        return [&, pr = PacketRay<Lanes>(sr) ](uint32_t first, uint32_t flagged)
            __attribute__((always_inline)) {
            const uint32_t count = flagged & ~detail::kEntersAhead;
            uint32_t at = count;
            auto on_lane = [&](const TrianglePacket& p, int lane) {
                TriangleHit th;
                if (!intersect_lane(sr, p, lane, ray.tmax, th)) return false;
                at = uint32_t(&p - &tree.packets[first]) * kPacketLanes + uint32_t(lane) + 1;
                return true;
            };
            // A leaf entered beyond the origin has no triangle behind it to drop. Skipping that
            // part of the test cannot change an answer (it drops only lanes intersect_triangle
            // rejects). One thread, two alternating pairs of runs: explode's shadow rays 0.878 /
            // 0.858 -> 0.907 / 0.909 of Embree on the refit tree, 0.999 / 0.997 -> 1.022 / 1.028 on
            // the rebuilt one; W1 and twist within noise.
            if (flagged & detail::kEntersAhead)
                blocked =
                    detail::for_candidates<PacketFilter::line>(tree, pr, first, count, on_lane);
            else
                blocked = detail::for_candidates<PacketFilter::line_and_behind>(tree, pr, first,
                                                                                count, on_lane);
            tris += at;
            if (blocked && cache) *cache = {tree.id, first, count};
            return blocked;
        };
    };
    detail::SlotRef first_leaf{0, 0};
    if (cache && cache->tree == tree.id && tree.id != 0) first_leaf = {cache->first, cache->count};
    detail::walk<detail::Query::any>(tree.wide, br, root_entry, ray.tmax, leaf_test,
                                     detail::leaf_memory_of(tree), counters, first_leaf);
    if (!blocked && cache) cache->tree = 0;  // a free ray: its neighbours are likely free too
    counters.tri_tests += tris;
    return blocked;
}

// The hit triangle's lane, for its normal once the walk is done; set with the hit, read only if
// there is one (left uninitialised: packets of rays keep eight of these).
struct HitLane {
    const TrianglePacket* packet;
    int lane;
};

// Keeps a triangle hit in `h` if it is closer, and where it lies in `at`.
inline void take_closer(const TrianglePacket& p, int lane, const TriangleHit& th, Hit& h,
                        HitLane& at) {
    if (!closer(th.t, p.prim[lane], h)) return;
    h = {th.t, p.prim[lane], th.u, th.v};
    at = {&p, lane};
}

// A closest hit once its walk is done: a miss's t becomes +inf, and a hit gives its triangle's
// geometric_normal when `normal` is not null.
inline void finish_closest(Hit& h, const HitLane& at, glm::vec3* normal) {
    if (!h.found())
        h.t = std::numeric_limits<float>::infinity();
    else if (normal)
        *normal = at.packet->geometric_normal(at.lane);
}

// With `normal`, a hit also gives its triangle's geometric_normal (triangle_packet.h), from the
// packet the walk has just read, as Embree's RTCHit gives Ng. A shadow ray leaves along it; read
// from the mesh, it cost misses on the index and vertex loads, which the walks never touch (perf:
// 69% of the benchmark's shadow set-up). One thread, two alternating pairs: W1's shadow pass 2.20-
// 2.25 -> 2.97-3.07 Mrays/s (Embree, from its Ng: 1.98-2.10 -> 2.64-2.80); primary rays 1-4%
// slower for it (twist's ratio to Embree 1.54 -> 1.50).
inline Hit trace_closest(const MeshTraceTree& tree, const Ray& ray, TraceCounters& counters,
                         glm::vec3* normal = nullptr) {
    Hit best;
    best.t = ray.tmax;
    HitLane at;
    closest_hit(
        tree, ray, best,
        [&](const TrianglePacket& p, int lane, const TriangleHit& th, Hit& h) {
            take_closer(p, lane, th, h, at);
        },
        counters);
    finish_closest(best, at, normal);
    return best;
}

inline bool trace_any(const MeshTraceTree& tree, const Ray& ray, TraceCounters& counters,
                      OccluderCache* cache = nullptr) {
    return any_hit(tree, ray, counters, cache);
}

}  // namespace dr
