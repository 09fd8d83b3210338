#include "bvh/wide.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <cassert>
#include <utility>

namespace dr {

namespace {

// The binary nodes that one wide node stands for: `b` opened, largest surface area first, while
// an interior node is left and opening it (one slot becomes two) still fits. Ties go to the
// lower slot, so the same binary tree always collapses the same way.
int open_slots(const Bvh& bvh, uint32_t b, uint32_t slots[kWidth]) {
    int n = 1;
    slots[0] = b;
    while (n < kWidth) {
        int widest = -1;
        float widest_area = -1.f;
        for (int k = 0; k < n; ++k) {
            const Node& node = bvh.nodes[slots[k]];
            if (node.is_leaf()) continue;
            const float a = node.box().area();
            if (a > widest_area) {
                widest = k;
                widest_area = a;
            }
        }
        if (widest < 0) break;
        const uint32_t c = bvh.nodes[slots[widest]].first;
        slots[widest] = c;
        slots[n++] = c + 1;
    }
    return n;
}

void set_slot_box(WideNode& w, int k, const Aabb& box) {
    for (int a = 0; a < 3; ++a) {
        w.lo[a][k] = box.min[a];
        w.hi[a][k] = box.max[a];
    }
}

}  // namespace

WideBvh collapse(const Bvh& bvh) {
    WideBvh wide;
    collapse_into(bvh, wide);
    return wide;
}

void collapse_into(const Bvh& bvh, WideBvh& wide) {
    wide.nodes.clear();
    wide.source.clear();
    wide.prims.clear();
    if (bvh.empty()) return;
    wide.prims.assign(bvh.prims.begin(), bvh.prims.end());
    wide.root_box = bvh.nodes[0].box();
    // A wide node takes at least one interior binary node, so this bounds the growth.
    const size_t most = bvh.nodes.size() / 2 + 1;
    wide.nodes.reserve(most);
    wide.source.reserve(most * kWidth);
    // (binary node to open, wide node that receives its slots)
    std::vector<std::pair<uint32_t, uint32_t>> todo{{0, 0}};
    wide.nodes.emplace_back();
    while (!todo.empty()) {
        const auto [b, w] = todo.back();
        todo.pop_back();
        uint32_t slots[kWidth];
        const int n = open_slots(bvh, b, slots);
        WideNode node{};
        uint32_t source[kWidth];
        for (int k = 0; k < kWidth; ++k) {
            source[k] = k < n ? slots[k] : kNoSource;
            set_slot_box(node, k, k < n ? bvh.nodes[slots[k]].box() : Aabb{});
            if (k >= n) continue;
            const Node& child = bvh.nodes[slots[k]];
            if (child.is_leaf()) {
                node.first[k] = child.first;
                node.count[k] = child.count;
            } else {
                node.first[k] = uint32_t(wide.nodes.size());
                wide.nodes.emplace_back();
                todo.emplace_back(slots[k], node.first[k]);
            }
        }
        wide.nodes[w] = node;
        if (wide.source.size() < wide.nodes.size() * kWidth)
            wide.source.resize(wide.nodes.size() * kWidth, kNoSource);
        std::copy(source, source + kWidth, wide.source.begin() + size_t(w) * kWidth);
    }
    wide.source.resize(wide.nodes.size() * kWidth, kNoSource);
}

void refresh(WideBvh& wide, const Bvh& bvh) {
    assert(wide.source.size() == wide.nodes.size() * kWidth);
    if (wide.empty()) return;
    wide.root_box = bvh.nodes[0].box();
    tbb::parallel_for(tbb::blocked_range<size_t>(0, wide.nodes.size(), 4096),
                      [&](const tbb::blocked_range<size_t>& r) {
                          for (size_t i = r.begin(); i < r.end(); ++i)
                              for (int k = 0; k < kWidth; ++k) {
                                  const uint32_t s = wide.source[i * kWidth + k];
                                  if (s != kNoSource)
                                      set_slot_box(wide.nodes[i], k, bvh.nodes[s].box());
                              }
                      });
}

}  // namespace dr
