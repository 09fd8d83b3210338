#include "bvh/rotate.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

#include <algorithm>
#include <atomic>
#include <utility>

#include "bvh/refit.h"

namespace dr {

namespace {

// A swap must save more than this share of the root's area. The SAH cost sums one term per node
// in double, so a saving near its rounding error could read as a rise; this is far above that
// error and far below the area of any node worth a swap.
constexpr double kMinGain = 1e-9;
// Subtrees with fewer descendants than this are laid out by one thread.
constexpr uint32_t kLayoutGrain = 1u << 13;

// One swap: the node in kid slot `xs` of `xp` trades places with the one in slot `ys` of `yp`.
struct Swap {
    uint32_t xp = 0, yp = 0;
    int xs = 0, ys = 0;
    double gain = 0;
};

// The rotation pass over the input tree's nodes, addressed by input index. Boxes change in
// `nodes` (only those of the children a swap gives new children); links live in `kids`.
struct Rotator {
    Node* nodes;
    std::array<uint32_t, 2>* kids;
    uint32_t* descendants;
    uint32_t* height;
    uint32_t* depth;
    double root_area;
    double min_gain;

    // What a run of rotate() calls found: swaps, the input's SAH terms and the area the swaps
    // saved.
    struct Tally {
        uint32_t rotations = 0;
        double sah = 0, saved = 0;
        void add(const Tally& o) {
            rotations += o.rotations;
            sah += o.sah;
            saved += o.saved;
        }
    };

    // Node i's term of the SAH cost, as compute_metrics counts it. Only i's parent changes i's
    // box, after this, so it is the input box's term.
    double sah_term(uint32_t i) const {
        const double rel = root_area > 0 ? area(i) / root_area : 1.0;
        return nodes[i].is_leaf() ? rel * nodes[i].count : rel;
    }

    // Top down: reads the input links of node i, and its children's level.
    void link(uint32_t i) {
        const Node& n = nodes[i];
        if (n.is_leaf()) return;
        kids[i] = {n.first, n.first + 1};
        depth[n.first] = depth[n.first + 1] = depth[i] + 1;
    }

    double area(uint32_t k) const { return nodes[k].box().area(); }

    // The area of the union of c0's and c1's boxes, taken in refit's order as every new box is,
    // so that a later refit computes the same bits.
    double union_area(uint32_t c0, uint32_t c1) const {
        Aabb box = nodes[c0].box();
        box.grow(nodes[c1].box());
        return box.area();
    }

    // Sets m's box, descendants and height from its current children.
    void refresh(uint32_t m) {
        const auto [c0, c1] = kids[m];
        Aabb box = nodes[c0].box();
        box.grow(nodes[c1].box());
        nodes[m].set_box(box);
        descendants[m] = 2 + descendants[c0] + descendants[c1];
        height[m] = 1 + std::max(height[c0], height[c1]);
    }

    // `parent`'s children with the one in `slot` replaced by `with`.
    std::array<uint32_t, 2> replaced(uint32_t parent, int slot, uint32_t with) const {
        std::array<uint32_t, 2> k = kids[parent];
        k[slot] = with;
        return k;
    }

    // The best swap of child kids[i][s] with a grandchild under the other child, if better than
    // `best` and within the height limit.
    void try_child_swaps(uint32_t i, int s, int64_t max_height, Swap& best) const {
        const uint32_t x = kids[i][s], c = kids[i][1 - s];
        if (nodes[c].is_leaf()) return;
        const double before = area(c);
        for (int u = 0; u < 2; ++u) {
            const auto k = replaced(c, u, x);
            const double gain = before - union_area(k[0], k[1]);
            const uint32_t h =
                1 + std::max(height[kids[c][u]], 1 + std::max(height[k[0]], height[k[1]]));
            if (gain > best.gain && int64_t(h) <= max_height) best = {i, c, s, u, gain};
        }
    }

    // The best swap of grandchild kids[a][0] with one under b.
    void try_grandchild_swaps(uint32_t a, uint32_t b, int64_t max_height, Swap& best) const {
        if (nodes[a].is_leaf() || nodes[b].is_leaf()) return;
        const double before = area(a) + area(b);
        for (int u = 0; u < 2; ++u) {
            const auto ka = replaced(a, 0, kids[b][u]), kb = replaced(b, u, kids[a][0]);
            const double gain = before - union_area(ka[0], ka[1]) - union_area(kb[0], kb[1]);
            const uint32_t h =
                2 + std::max({height[ka[0]], height[ka[1]], height[kb[0]], height[kb[1]]});
            if (gain > best.gain && int64_t(h) <= max_height) best = {a, b, 0, u, gain};
        }
    }

    // Bottom up: once every node below i is final, applies the best swap at i (if any).
    void rotate(uint32_t i, Tally& tally) {
        tally.sah += sah_term(i);
        if (nodes[i].is_leaf()) {
            descendants[i] = 0;
            height[i] = 1;
            return;
        }
        const auto [a, b] = kids[i];
        const uint32_t tall = 1 + std::max(height[a], height[b]);
        // No swap makes a subtree reach past the level limit, unless it already did.
        const int64_t max_height =
            std::max(int64_t(kRotateMaxLevels) - int64_t(depth[i]), int64_t(tall));
        Swap best;
        best.gain = min_gain;
        try_child_swaps(i, 0, max_height, best);
        try_child_swaps(i, 1, max_height, best);
        try_grandchild_swaps(a, b, max_height, best);
        if (best.gain > min_gain) {
            ++tally.rotations;
            tally.saved += best.gain;
            std::swap(kids[best.xp][best.xs], kids[best.yp][best.ys]);
            // The children whose children changed; i's own box is the same union as before.
            if (best.xp != i) refresh(best.xp);
            refresh(best.yp);
        }
        const auto [c0, c1] = kids[i];
        descendants[i] = 2 + descendants[c0] + descendants[c1];
        height[i] = 1 + std::max(height[c0], height[c1]);
    }
};

// Links top down, then rotates bottom up, over the whole array: valid for any tree whose
// children come after their parents.
Rotator::Tally rotate_serial(Rotator& r, uint32_t n) {
    for (uint32_t i = 0; i < n; ++i) r.link(i);
    Rotator::Tally tally;
    for (uint32_t i = n; i-- > 0;) r.rotate(i, tally);
    return tally;
}

// Links nodes [lo, hi) top down. Returns false, having written nothing outside the range, at an
// interior node whose children are not after it inside the range.
bool link_range(Rotator& r, uint32_t lo, uint32_t hi) {
    for (uint32_t i = lo; i < hi; ++i) {
        const Node& n = r.nodes[i];
        if (!n.is_leaf() && (n.first <= i || n.first + 1 >= hi)) return false;
        r.link(i);
    }
    return true;
}

// The subtrees a few levels down in parallel, then the levels above them: refit's plan. Each
// node's swap depends only on its own subtree, so the result is the serial pass's; the tallies are
// summed in task order, whatever ran where.
Rotator::Tally rotate_parallel(Rotator& r, const Bvh& bvh) {
    const uint32_t n = uint32_t(bvh.nodes.size());
    if (n < refit_detail::kParallelNodes) return rotate_serial(r, n);
    const refit_detail::Plan plan(bvh);
    if (!plan.ok) return rotate_serial(r, n);
    for (size_t k = 0; k < plan.top_count; ++k) r.link(plan.top[k]);
    // Linking writes only the workspace, so a range found open leaves the serial pass to start
    // afresh.
    std::atomic<bool> closed = true;
    tbb::parallel_for(size_t(0), plan.task_count, [&](size_t t) {
        if (!link_range(r, plan.task_lo[t], plan.task_hi[t])) closed = false;
    });
    if (!closed) return rotate_serial(r, n);
    std::array<Rotator::Tally, refit_detail::kTopNodes / 2 + 1> tallies{};
    tbb::parallel_for(tbb::blocked_range<size_t>(0, plan.task_count, 1),
                      [&](const tbb::blocked_range<size_t>& range) {
                          for (size_t t = range.begin(); t < range.end(); ++t) {
                              const uint32_t lo = plan.task_lo[t], hi = plan.task_hi[t];
                              for (uint32_t i = hi; i-- > lo;) r.rotate(i, tallies[t]);
                          }
                      });
    Rotator::Tally total;
    for (size_t t = 0; t < plan.task_count; ++t) total.add(tallies[t]);
    for (size_t k = plan.top_count; k-- > 0;) r.rotate(plan.top[k], total);
    return total;
}

// Lays the relinked tree out as the builder does: a node's children are a pair at its range's
// start, the first child's descendants next, then the second's. Output index k holds input node
// order[k]; an interior one's descendants fill [start[k], start[k] + descendants).
struct Layout {
    const Node* pool;
    const std::array<uint32_t, 2>* kids;
    const uint32_t* descendants;
    uint32_t* order;
    uint32_t* start;
    Node* out;

    void place(uint32_t k) {
        const uint32_t in = order[k];
        Node node = pool[in];
        if (!node.is_leaf()) {
            const uint32_t s = start[k];
            const auto [c0, c1] = kids[in];
            node.first = s;
            order[s] = c0;
            order[s + 1] = c1;
            start[s] = s + 2;
            start[s + 1] = s + 2 + descendants[c0];
        }
        out[k] = node;
    }

    // The subtree at output index k, whose order and start are set.
    void subtree(uint32_t k) {
        const uint32_t d = descendants[order[k]];
        place(k);
        if (d == 0) return;
        const uint32_t s = start[k];
        if (d < kLayoutGrain) {
            for (uint32_t j = s; j < s + d; ++j) place(j);
            return;
        }
        tbb::parallel_invoke([&] { subtree(s); }, [&] { subtree(s + 1); });
    }
};

void lay_out(Bvh& bvh, RotateWorkspace& ws) {
    Layout layout{bvh.nodes.data(), ws.kids.data(),  ws.descendants.data(),
                  ws.order.data(),  ws.start.data(), ws.out.data()};
    ws.order[0] = 0;
    ws.start[0] = 1;
    layout.subtree(0);
    std::swap(bvh.nodes, ws.out);
}

void size_workspace(RotateWorkspace& ws, size_t n) {
    ws.kids.resize(n);
    ws.descendants.resize(n);
    ws.height.resize(n);
    ws.depth.resize(n);
    ws.order.resize(n);
    ws.start.resize(n);
    ws.out.resize(n);
}

}  // namespace

RotateStats rotate_tree(Bvh& bvh, RotateWorkspace& ws) {
    RotateStats stats;
    const size_t n = bvh.nodes.size();
    size_workspace(ws, n);
    if (n == 0) return stats;
    ws.depth[0] = 0;
    const double root_area = bvh.nodes[0].box().area();
    Rotator rotator{bvh.nodes.data(), ws.kids.data(), ws.descendants.data(), ws.height.data(),
                    ws.depth.data(),  root_area,      kMinGain * root_area};
    const Rotator::Tally tally = rotate_parallel(rotator, bvh);
    stats.rotations = tally.rotations;
    stats.sah_before = stats.sah_after = tally.sah;
    if (tally.rotations == 0) return stats;
    lay_out(bvh, ws);
    stats.sah_after = tally.sah - tally.saved / root_area;
    return stats;
}

}  // namespace dr
