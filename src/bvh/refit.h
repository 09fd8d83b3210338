#pragma once
// Refit: recompute every box from current primitive positions, keeping the tree's shape. Children
// come after their parents, so leaves are refit independently and one reverse sweep finishes the
// interior bottom-up: O(N), no recursion and no memory allocated.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <cassert>
#include <span>

#include "bvh/bvh.h"

namespace dr {

// leaf_bounds(std::span<const uint32_t> prims) -> Aabb over those primitives, exactly as a fresh
// build would compute it (so that refit bounds equal rebuild bounds bit for bit).
template <class LeafBounds>
void refit_with_leaf_bounds(Bvh& bvh, LeafBounds&& leaf_bounds) {
    Node* nodes = bvh.nodes.data();
    const uint32_t* prims = bvh.prims.data();
    const size_t n = bvh.nodes.size();
    tbb::parallel_for(
        tbb::blocked_range<size_t>(0, n, 4096), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t i = r.begin(); i < r.end(); ++i)
                if (nodes[i].is_leaf())
                    nodes[i].set_box(leaf_bounds(
                        std::span<const uint32_t>(prims + nodes[i].first, nodes[i].count)));
        });
    for (size_t i = n; i-- > 0;) {
        Node& node = nodes[i];
        if (node.is_leaf()) continue;
        assert(node.first > i && "children must come after their parent");
        Aabb box = nodes[node.first].box();
        box.grow(nodes[node.first + 1].box());
        node.set_box(box);
    }
}

}  // namespace dr
