#pragma once
// Selective restructuring (after Yoon, Curtis and Manocha 2007; Lauterbach et al. 2006): after a
// refit, rebuild only the subtrees whose quality fell since their build, each within its own node
// range. A subtree rooted at r with L leaves owns r and the 2L - 2 nodes starting at
// nodes[r].first (the contract's contiguous descendants); its rebuild has exactly L leaves, fills
// exactly that range and reuses exactly the primitive slots its old leaves held, so no node or
// primitive slot outside the subtree moves. The tree's shape changes, so a trace tree derived
// from it is remade after a call that rebuilt anything, as after a full build.
#include <tbb/enumerable_thread_specific.h>

#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "bvh/build.h"

namespace dr {

// The memory one subtree rebuild needs besides the builder's workspace, kept between calls.
struct SubtreeScratch {
    std::vector<uint32_t> stack;
    std::vector<uint32_t> leaves;     // the old leaves' node indices, by first prim slot
    std::vector<uint32_t> run_start;  // maximal runs of contiguous prim slots: first slot
    std::vector<uint32_t> run_pos;    // position of each run in the concatenated slot order
    std::vector<uint32_t> ids;        // primitive ids in concatenated slot order
    std::vector<Aabb> boxes;          // their boxes, what the subtree is built over
    Bvh local;                        // the subtree built alone, over positions 0..P-1
    std::vector<Node> tree;           // the local tree while its leaf count is adjusted
    std::vector<uint32_t> parent;     // of each node of `tree`
    std::vector<uint32_t> order;      // positions in leaf order: tree leaves index into it
    std::vector<std::pair<double, uint32_t>> heap;
    std::vector<uint32_t> leaf_count;  // leaves below each node of `tree`
    std::vector<double> tree_cost;     // unnormalised SAH cost below each node of `tree`
    std::vector<uint32_t> place;       // (tree node, slot, descendants) triples for the layout
    std::vector<uint32_t> path;        // the ancestors of a subtree's root
    std::vector<Node> old_nodes;       // the tree before a top treelet rebuild moves subtrees
    std::vector<float> old_quality;    // their quality at build, moved with them
};

// What one thread needs to rebuild subtrees while others rebuild theirs.
struct SubtreeWorker {
    BuildWorkspace workspace;
    SubtreeScratch scratch;
};

// One workspace per thread, made on first use. Behind a pointer because a thread-specific
// container's move may throw, and the trees' owners (vectors of meshes) must move without
// throwing; a copy starts without any, since they hold nothing but reusable memory.
struct SubtreeWorkers {
    std::unique_ptr<tbb::enumerable_thread_specific<SubtreeWorker>> each;
    SubtreeWorkers() = default;
    SubtreeWorkers(const SubtreeWorkers&) {}
    SubtreeWorkers& operator=(const SubtreeWorkers&) { return *this; }
    SubtreeWorkers(SubtreeWorkers&&) noexcept = default;
    SubtreeWorkers& operator=(SubtreeWorkers&&) noexcept = default;
};

// Each node's subtree quality when it was last built: the SAH cost of its subtree (interior
// nodes 1, leaves their count, each times its area) relative to its own box area. Recorded after
// every full build, updated for each rebuilt subtree. The rest is per-call state kept here (and
// per thread, in `workers`) so that a tree maintained every frame allocates nothing after its
// first calls.
struct SubtreeQuality {
    std::vector<float> at_build;
    // Subtrees with fewer primitives are never rebuilt alone: their rebuild gains little.
    uint32_t min_prims = 256;
    // At most this share of the primitives is rebuilt per call, which bounds the call's time.
    double max_share = 0.25;
    // A degraded root gets the top of its tree rebuilt over this many subtrees as units; 0, the
    // default, never: on an exploding mesh it left a higher SAH cost a few frames on than
    // subtree rebuilds alone (docs/performance.md).
    uint32_t top_units = 0;

    // The roots the last call rebuilt, as indexed before its top treelet (if any) moved them.
    std::vector<uint32_t> rebuilt;

    std::vector<double> cost;      // current unnormalised subtree cost (sum of area * weight)
    std::vector<uint32_t> prims;   // primitives under each node
    std::vector<uint32_t> leaves;  // leaves under each node
    std::vector<std::pair<double, uint32_t>> candidates;
    std::vector<uint32_t> ancestors;
    std::vector<uint32_t> chosen;         // the subtrees tried this call
    std::vector<uint32_t> chosen_leaves;  // each one's leaf count if rebuilt, else 0
    SubtreeScratch scratch;
    SubtreeWorkers workers;
};

void record_subtree_quality(const Bvh& bvh, SubtreeQuality& q);

struct SubtreeRebuildStats {
    uint32_t subtrees = 0;   // subtrees rebuilt
    uint32_t prims = 0;      // primitives under them
    uint32_t top_units = 0;  // units of the top treelet rebuilt (0: the top was left as it was)
    // The tree's unnormalised SAH cost before and after the call: what the rebuilds took off.
    double cost_before = 0, cost_after = 0;
};

// After a refit: finds the top-most subtrees (never the root) whose quality ratio grew by more
// than the factor `growth` since their build, prefers those whose share of the tree's SAH cost
// grew most, and tries at most q.max_share of the primitives: each with build_bvh over its
// primitives' current boxes, kept only where that lowers its SAH cost, written back into exactly
// its own node range and prim slots. Then refits the nodes above them, and if q.top_units > 0
// and the root's ratio grew by more than `growth`, rebuilds the top treelet over that many units
// (below).
// prim_boxes[i] is primitive i's current box (triangle_boxes in bvh/mesh_bvh.h); the node boxes
// come out bit for bit what a refit computes. Deterministic for any thread count. A tree whose
// quality was not recorded (sizes differ) gets it recorded and nothing rebuilt. Throws
// InputError for a growth factor that is not a finite number >= 1.
SubtreeRebuildStats rebuild_degraded_subtrees(Bvh& bvh, std::span<const Aabb> prim_boxes,
                                              double growth, const BuildOptions& options,
                                              BuildWorkspace& workspace, SubtreeQuality& q);

// Rebuilds the subtree rooted at `root` in place (as above: its range, its prim slots, exactly
// its leaf count) and recomputes the boxes of its ancestors. Returns false, with the tree
// unchanged, for a leaf, for a subtree not laid out in one contiguous range, or when no tree with
// exactly its leaf count fits its prim slots (possible only when those slots are not contiguous).
bool rebuild_subtree(Bvh& bvh, uint32_t root, std::span<const Aabb> prim_boxes,
                     const BuildOptions& options, BuildWorkspace& workspace,
                     SubtreeScratch& scratch);

// For a tree laid out as the contract says (every node's descendants in one range after its first
// child): rebuilds the top of the tree as a tree over `units` subtrees (fewer if the tree has fewer
// leaves): the largest nodes are opened from the root down until there are that many, the nodes
// above them are rebuilt by SAH over the subtrees' boxes as units, and each subtree moves, whole
// and unchanged, to where the new top's layout puts it. This is a rebuild of the root's range:
// nodes move, but no primitive slot does, and every box stays exact. The subtrees' quality at
// build moves with them when q.at_build is sized for the tree; the top's is recorded. Returns
// the number of units, or 0 with the tree as it was: for a tree of one leaf, for `units` 0, or
// when the new top would not lower the tree's SAH cost.
uint32_t rebuild_top_treelet(Bvh& bvh, uint32_t units, BuildWorkspace& workspace,
                             SubtreeQuality& q);

}  // namespace dr
