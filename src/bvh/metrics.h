#pragma once
#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include "bvh/bvh.h"

namespace dr {

struct TreeMetrics {
    // Expected cost of a random ray, with traversal step and primitive test both costing 1:
    // sum over interior nodes of A(n)/A(root) + sum over leaves of count * A(n)/A(root).
    double sah_cost = 0;
    double total_volume = 0;  // summed over all nodes
    double total_area = 0;    // summed over all nodes
    uint32_t depth = 0;       // levels on the longest root-to-leaf path (a lone leaf: 1)
    uint32_t node_count = 0;
    uint32_t leaf_count = 0;
    uint32_t max_leaf_size = 0;
};

TreeMetrics compute_metrics(const Bvh& bvh);

// The validator: structure (children after parents, sibling pairs in range, every primitive in
// exactly one leaf), containment (primitive in leaf, child in parent) and tightness (every box
// equals, bit for bit, the union of what it holds). Returns one line per problem, at most
// `max_problems`; empty means valid.
std::vector<std::string> validate(const Bvh& bvh, std::span<const Aabb> prim_boxes,
                                  size_t max_problems = 20);

}  // namespace dr
