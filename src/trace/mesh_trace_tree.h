#pragma once
// What rays walk: the wide tree of a mesh's binary tree, with each leaf's triangles copied into
// packets of eight (their current vertices and ids, in leaf order), so that a leaf is one or two
// runs of memory rather than scattered vertices through the index array. A wide leaf slot's
// `first` is its first packet; its count is still its triangles.
#include <cstdint>
#include <glm/glm.hpp>
#include <vector>

#include "bvh/build.h"
#include "bvh/bvh.h"
#include "geom/mesh.h"
#include "trace/triangle_packet.h"
#include "trace/wide_bvh.h"

namespace dr {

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

// The leaf that blocked the last shadow ray of a run of neighbouring ones, for any hit to test
// before it walks from the root: neighbouring shadow rays tend to be blocked by the same leaf.
// Testing some of the tree's own triangles first cannot change the answer, only the work, so an
// entry that no longer blocks merely costs its test; the tree id keeps a leaf of one tree from
// being read in another, whose packets are laid out differently. Keep one per run of coherent
// rays (a light and a span of pixels), and start each run empty where the work counted per ray
// must not depend on what ran before.
struct OccluderCache {
    uint64_t tree = 0;  // MeshTraceTree::id of the leaf below; 0: empty
    uint32_t first = 0, count = 0;
};

// After a build of `bvh` over `mesh`: collapse it and gather the triangles.
MeshTraceTree make_trace_tree(const Bvh& bvh, const TriangleMesh& mesh);
// The same into `tree`, reusing its storage (for rebuilds during an animation).
void remake_trace_tree(MeshTraceTree& tree, const Bvh& bvh, const TriangleMesh& mesh);
// Before a rebuild of the tree's binary tree: lends the packets' memory, which the remake after
// the build rewrites anyway, to the build's references (BuildWorkspace::lent), so that a rebuild
// holds no references beside the trees (a packet's 320 bytes hold at most eight triangles, more
// than eight 32-byte references). The tree is not to be traced, refit or lent again until it is
// remade (rebuild_mesh_tree in bvh/mesh_bvh.h does all three steps).
void lend_packet_memory(MeshTraceTree& tree, BuildWorkspace& workspace);
// refit(bvh, mesh) with its trace tree (made from this bvh) in the same pass: each leaf gathers
// its triangles' vertices into its packets and bounds those, and each new box also goes to its
// wide slot. One pass over the mesh and the nodes rather than three.
void refit_mesh_tree(Bvh& bvh, MeshTraceTree& tree, const TriangleMesh& mesh);

}  // namespace dr
