#pragma once
// Restructuring a refit tree by tree rotations (Kopta et al. 2012): at every interior node, bottom
// up, one child may swap with a grandchild, or a grandchild of one child with a grandchild of the
// other, where that lowers the surface area of the node's children. Neither the node's box nor any
// leaf changes, so the SAH cost drops by exactly the area the swap saves. The swaps relink nodes;
// the tree is then laid out again so that it keeps the contract of docs/design.md.
#include <array>
#include <cstdint>
#include <vector>

#include "bvh/bvh.h"

namespace dr {

// The memory a rotation pass needs besides the tree, kept between calls: after the first call on a
// tree of a given size, rotate_tree allocates nothing.
struct RotateWorkspace {
    std::vector<std::array<uint32_t, 2>> kids;  // an interior node's children, by input index
    std::vector<uint32_t> descendants;          // a node's descendant count after the swaps
    std::vector<uint32_t> height;               // levels in a node's subtree (a leaf: 1)
    std::vector<uint32_t> depth;                // a node's level in the input tree (the root: 0)
    std::vector<uint32_t> order;                // output index -> input index
    std::vector<uint32_t> start;                // output index -> its first child's output index
    std::vector<Node> out;                      // the tree laid out again; swapped into the Bvh
};

// The most levels a rotation may give a tree: the builder's bound, within traversal's stack.
inline constexpr uint32_t kRotateMaxLevels = 96;

struct RotateStats {
    uint32_t rotations = 0;
    // compute_metrics(bvh).sah_cost before and after, up to rounding: the same terms summed in
    // another order, the after cost as the before cost less what the swaps saved.
    double sah_before = 0, sah_after = 0;
};

// Rotations over a tree whose boxes are current (just built or refit). Lowers the SAH cost, or
// leaves the tree untouched where no swap would; leaves keep their primitive ranges and boxes,
// every interior box stays the exact union of its children's, and the output is laid out as the
// builder lays out a tree (children after parents, each node's descendants in one range from its
// first child). The output is no deeper than the larger of the input's depth and kRotateMaxLevels.
// Deterministic: the same tree gives the same output on any thread count. A call that swaps
// trades bvh.nodes' buffer with the workspace's, so pointers into the nodes do not survive it.
RotateStats rotate_tree(Bvh& bvh, RotateWorkspace& ws);

}  // namespace dr
