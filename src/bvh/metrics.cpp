#include "bvh/metrics.h"

#include <algorithm>
#include <cstring>
#include <sstream>

namespace dr {

TreeMetrics compute_metrics(const Bvh& bvh) {
    TreeMetrics m;
    if (bvh.empty()) return m;
    m.node_count = uint32_t(bvh.nodes.size());
    const double root_area = bvh.nodes[0].box().area();
    // Depth per node: parents come first, so one forward sweep suffices.
    std::vector<uint32_t> level(bvh.nodes.size(), 1);
    for (size_t i = 0; i < bvh.nodes.size(); ++i) {
        const Node& n = bvh.nodes[i];
        const Aabb box = n.box();
        m.total_volume += box.volume();
        m.total_area += box.area();
        const double rel = root_area > 0 ? box.area() / root_area : 1.0;
        if (n.is_leaf()) {
            ++m.leaf_count;
            m.max_leaf_size = std::max(m.max_leaf_size, n.count);
            m.sah_cost += rel * n.count;
            m.depth = std::max(m.depth, level[i]);
        } else {
            m.sah_cost += rel;
            level[n.first] = level[n.first + 1] = level[i] + 1;
        }
    }
    return m;
}

namespace {

std::string describe(const Aabb& b) {
    std::ostringstream s;
    s.precision(9);
    s << "[" << b.min.x << " " << b.min.y << " " << b.min.z << " .. " << b.max.x << " " << b.max.y
      << " " << b.max.z << "]";
    return s.str();
}

bool same_bits(const Aabb& a, const Aabb& b) {
    return std::memcmp(&a, &b, sizeof(Aabb)) == 0;
}

}  // namespace

std::vector<std::string> validate(const Bvh& bvh, std::span<const Aabb> prim_boxes,
                                  size_t max_problems) {
    std::vector<std::string> problems;
    auto report = [&](const std::string& p) {
        if (problems.size() < max_problems) problems.push_back(p);
    };
    const size_t n = bvh.nodes.size();
    if (n == 0) {
        if (!prim_boxes.empty()) report("the tree is empty but there are primitives");
        return problems;
    }
    std::vector<uint32_t> seen(prim_boxes.size(), 0);
    std::vector<uint8_t> reached(n, 0);
    reached[0] = 1;
    for (size_t i = 0; i < n; ++i) {
        const Node& node = bvh.nodes[i];
        const std::string name = "node " + std::to_string(i);
        if (!reached[i]) report(name + " is not reachable from the root");
        Aabb exact;
        if (node.is_leaf()) {
            if (size_t(node.first) + node.count > bvh.prims.size()) {
                report(name + ": leaf range runs past the primitive array");
                continue;
            }
            for (uint32_t k = 0; k < node.count; ++k) {
                const uint32_t p = bvh.prims[node.first + k];
                if (p >= prim_boxes.size()) {
                    report(name + ": primitive id " + std::to_string(p) + " out of range");
                    continue;
                }
                ++seen[p];
                if (!node.box().contains(prim_boxes[p]))
                    report(name + ": primitive " + std::to_string(p) + " lies outside its leaf");
                exact.grow(prim_boxes[p]);
            }
        } else {
            if (node.first <= i || size_t(node.first) + 1 >= n) {
                report(name + ": children " + std::to_string(node.first) +
                       " must come after it and inside the array");
                continue;
            }
            for (uint32_t c = node.first; c <= node.first + 1; ++c) {
                if (reached[c]) report("node " + std::to_string(c) + " has two parents");
                reached[c] = 1;
                if (!node.box().contains(bvh.nodes[c].box()))
                    report("node " + std::to_string(c) + " lies outside its parent " +
                           std::to_string(i));
                exact.grow(bvh.nodes[c].box());
            }
        }
        if (!same_bits(exact, node.box()))
            report(name + ": box " + describe(node.box()) + " is not tight; exact " +
                   describe(exact));
    }
    for (size_t p = 0; p < seen.size(); ++p)
        if (seen[p] != 1)
            report("primitive " + std::to_string(p) + " is in " + std::to_string(seen[p]) +
                   " leaves, expected 1");
    return problems;
}

}  // namespace dr
