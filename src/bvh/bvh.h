#pragma once
// The tree (the contract in docs/design.md): a flat array of 32-byte nodes. A leaf (count > 0)
// covers prims[first, first + count); an interior node (count == 0) has the sibling pair first,
// first + 1 as children, and children always come after their parent. The tree owns a permutation
// of primitive ids, never the mesh.
#include <cstdint>
#include <glm/glm.hpp>
#include <vector>

#include "geom/aabb.h"

namespace dr {

struct Node {
    glm::vec3 min;
    uint32_t first;
    glm::vec3 max;
    uint32_t count;

    bool is_leaf() const { return count > 0; }
    Aabb box() const { return {min, max}; }
    void set_box(const Aabb& b) {
        min = b.min;
        max = b.max;
    }
};
static_assert(sizeof(Node) == 32, "the node layout is part of the tree's contract");

struct Bvh {
    std::vector<Node> nodes;      // nodes[0] is the root
    std::vector<uint32_t> prims;  // primitive ids, grouped by leaf

    bool empty() const { return nodes.empty(); }
    Aabb bounds() const { return nodes.empty() ? Aabb{} : nodes[0].box(); }
};

}  // namespace dr
