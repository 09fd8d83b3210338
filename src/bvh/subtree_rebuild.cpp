#include "bvh/subtree_rebuild.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "geom/mesh.h"

namespace dr {

namespace {

// The node format's count field could hold more, but the trace tree packs at most this many
// triangles a leaf.
constexpr uint32_t kMaxLeafPrims = 255;

// A node's subtree cost relative to its own area. A box without area has only descendants
// without area, so its cost is 0 and so is its ratio.
float quality_ratio(double cost, float area) {
    return area > 0.f ? float(cost / double(area)) : 0.f;
}

// cost and prims of node i from its children's (already swept).
void sweep_node(const Bvh& bvh, size_t i, SubtreeQuality& q) {
    const Node& n = bvh.nodes[i];
    const double area = n.box().area();
    if (n.is_leaf()) {
        q.cost[i] = area * n.count;
        q.prims[i] = n.count;
        q.leaves[i] = 1;
    } else {
        q.cost[i] = area + q.cost[n.first] + q.cost[n.first + 1];
        q.prims[i] = q.prims[n.first] + q.prims[n.first + 1];
        q.leaves[i] = q.leaves[n.first] + q.leaves[n.first + 1];
    }
}

void sweep_all(const Bvh& bvh, SubtreeQuality& q) {
    q.cost.resize(bvh.nodes.size());
    q.prims.resize(bvh.nodes.size());
    q.leaves.resize(bvh.nodes.size());
    for (size_t i = bvh.nodes.size(); i-- > 0;) sweep_node(bvh, i, q);
}

// Recomputes the quality of a rebuilt subtree: its root and its range [lo, hi).
void record_range(const Bvh& bvh, uint32_t root, uint32_t lo, uint32_t hi, SubtreeQuality& q) {
    for (uint32_t i = hi; i-- > lo;) {
        sweep_node(bvh, i, q);
        q.at_build[i] = quality_ratio(q.cost[i], bvh.nodes[i].box().area());
    }
    sweep_node(bvh, root, q);
    q.at_build[root] = quality_ratio(q.cost[root], bvh.nodes[root].box().area());
}

// The box refit computes for node i: its primitives' boxes in slot order, or its children's.
void recompute_box(Bvh& bvh, size_t i, std::span<const Aabb> prim_boxes) {
    Node& n = bvh.nodes[i];
    Aabb box;
    if (n.is_leaf()) {
        for (uint32_t k = 0; k < n.count; ++k) box.grow(prim_boxes[bvh.prims[n.first + k]]);
    } else {
        box = bvh.nodes[n.first].box();
        box.grow(bvh.nodes[n.first + 1].box());
    }
    n.set_box(box);
}

// The nodes from the root down to `target`'s parent, into `path`; false if `target` is not
// reached. Every node's descendants fill one range after its first child, made of its two
// children and their own ranges; so of two interior children, the one whose range starts first
// ends where the other's starts.
bool find_path(const Bvh& bvh, uint32_t target, std::vector<uint32_t>& path) {
    path.clear();
    uint32_t n = 0;
    while (n != target) {
        const Node& node = bvh.nodes[n];
        if (node.is_leaf() || node.first <= n) return false;
        path.push_back(n);
        const uint32_t a = node.first, b = a + 1;
        if (target == a || target == b) return true;
        const Node& na = bvh.nodes[a];
        const Node& nb = bvh.nodes[b];
        if (na.is_leaf()) {
            n = b;
        } else if (nb.is_leaf()) {
            n = a;
        } else if (na.first < nb.first) {
            n = target < nb.first ? a : b;
        } else {
            n = target < na.first ? b : a;
        }
    }
    return true;
}

// The subtree's old leaves and primitive slots. Fills s.leaves (sorted by first slot), the runs
// of contiguous slots and the ids in slot order; returns the leaf count, or 0 if the subtree's
// nodes do not fill [first, first + 2L - 2) below the root.
uint32_t gather(const Bvh& bvh, uint32_t root, SubtreeScratch& s) {
    const uint32_t lo = bvh.nodes[root].first;
    const size_t n = bvh.nodes.size();
    s.stack.assign({lo, lo + 1});
    s.leaves.clear();
    uint32_t highest = lo + 1;
    while (!s.stack.empty()) {
        const uint32_t i = s.stack.back();
        s.stack.pop_back();
        if (i >= n) return 0;
        highest = std::max(highest, i);
        const Node& node = bvh.nodes[i];
        if (node.is_leaf()) {
            s.leaves.push_back(i);
        } else {
            if (node.first <= i) return 0;
            s.stack.push_back(node.first);
            s.stack.push_back(node.first + 1);
        }
    }
    const uint32_t leaves = uint32_t(s.leaves.size());
    if (highest >= lo + 2 * leaves - 2) return 0;
    std::sort(s.leaves.begin(), s.leaves.end(),
              [&](uint32_t a, uint32_t b) { return bvh.nodes[a].first < bvh.nodes[b].first; });
    s.run_start.clear();
    s.run_pos.clear();
    s.ids.clear();
    uint32_t run_end = 0;
    for (uint32_t leaf : s.leaves) {
        const Node& node = bvh.nodes[leaf];
        if (s.run_start.empty() || node.first != run_end) {
            s.run_start.push_back(node.first);
            s.run_pos.push_back(uint32_t(s.ids.size()));
        }
        run_end = node.first + node.count;
        s.ids.insert(s.ids.end(), bvh.prims.begin() + node.first, bvh.prims.begin() + run_end);
    }
    return leaves;
}

// The prim slot of position p in the concatenated slot order.
uint32_t slot_of(const SubtreeScratch& s, uint32_t p) {
    const size_t run =
        size_t(std::upper_bound(s.run_pos.begin(), s.run_pos.end(), p) - s.run_pos.begin()) - 1;
    return s.run_start[run] + (p - s.run_pos[run]);
}

// Whether positions [b, e) cross from one run of slots into another.
bool straddles(const SubtreeScratch& s, uint32_t b, uint32_t e) {
    const auto next = std::upper_bound(s.run_pos.begin(), s.run_pos.end(), b);
    return next != s.run_pos.end() && *next < e;
}

Aabb positions_box(const SubtreeScratch& s, uint32_t b, uint32_t e) {
    Aabb box;
    for (uint32_t k = b; k < e; ++k) box.grow(s.boxes[s.order[k]]);
    return box;
}

// Turns leaf t of the local tree into an interior node over two leaves, positions [b, mid) and
// [mid, e); children are appended, so they come after their parent.
void split_leaf_at(SubtreeScratch& s, uint32_t t, uint32_t mid) {
    const uint32_t b = s.tree[t].first, e = b + s.tree[t].count;
    const uint32_t c = uint32_t(s.tree.size());
    for (auto [lo, hi] : {std::pair{b, mid}, std::pair{mid, e}}) {
        Node child{};
        child.set_box(positions_box(s, lo, hi));
        child.first = lo;
        child.count = hi - lo;
        s.tree.push_back(child);
        s.parent.push_back(t);
    }
    s.tree[t].first = c;
    s.tree[t].count = 0;
}

// Splits every leaf that crosses a run boundary at the boundary; returns the leaves added.
uint32_t split_straddlers(SubtreeScratch& s) {
    uint32_t added = 0;
    for (uint32_t t = 0; t < s.tree.size(); ++t) {
        const Node node = s.tree[t];
        if (!node.is_leaf() || !straddles(s, node.first, node.first + node.count)) continue;
        split_leaf_at(s, t, *std::upper_bound(s.run_pos.begin(), s.run_pos.end(), node.first));
        ++added;
    }
    return added;
}

// Whether interior node t's two children are leaves that may merge into one; if so, `cost` is
// what the merge adds to the subtree's unnormalised SAH cost (negative when it saves).
bool merge_cost(const SubtreeScratch& s, uint32_t t, double& cost) {
    const Node& n = s.tree[t];
    if (n.is_leaf()) return false;
    const Node& l = s.tree[n.first];
    const Node& r = s.tree[n.first + 1];
    if (!l.is_leaf() || !r.is_leaf()) return false;
    const uint32_t count = l.count + r.count;
    if (count > kMaxLeafPrims || straddles(s, l.first, l.first + count)) return false;
    const double a = n.box().area();
    cost = a * count - a - double(l.box().area()) * l.count - double(r.box().area()) * r.count;
    return true;
}

// Min-heap on (cost, node): the cheapest merge first, ties to the lower node.
void push_merge(SubtreeScratch& s, uint32_t t) {
    double c = 0;
    if (!merge_cost(s, t, c)) return;
    s.heap.emplace_back(c, t);
    std::push_heap(s.heap.begin(), s.heap.end(), std::greater<>());
}

// Merges the cheapest sibling leaf pairs until `leaves` reaches `target`.
bool merge_down(SubtreeScratch& s, uint32_t& leaves, uint32_t target) {
    s.heap.clear();
    for (uint32_t t = 0; t < s.tree.size(); ++t) push_merge(s, t);
    while (leaves > target) {
        if (s.heap.empty()) return false;
        std::pop_heap(s.heap.begin(), s.heap.end(), std::greater<>());
        const uint32_t t = s.heap.back().second;
        s.heap.pop_back();
        double unused = 0;
        if (!merge_cost(s, t, unused)) continue;
        const Node& l = s.tree[s.tree[t].first];
        s.tree[t].count = l.count + s.tree[s.tree[t].first + 1].count;
        s.tree[t].first = l.first;
        --leaves;
        if (t != 0) push_merge(s, s.parent[t]);
    }
    return true;
}

// Splits leaf t at the object median along the longest axis of its centroids (ties by position,
// so that equal centroids still split).
void split_leaf_median(SubtreeScratch& s, uint32_t t) {
    const uint32_t b = s.tree[t].first, e = b + s.tree[t].count;
    Aabb centroids;
    for (uint32_t k = b; k < e; ++k) centroids.grow(s.boxes[s.order[k]].center());
    const int axis = centroids.longest_axis();
    const uint32_t mid = b + (e - b) / 2;
    std::nth_element(s.order.begin() + b, s.order.begin() + mid, s.order.begin() + e,
                     [&](uint32_t x, uint32_t y) {
                         const float cx = s.boxes[x].center()[axis];
                         const float cy = s.boxes[y].center()[axis];
                         return cx < cy || (cx == cy && x < y);
                     });
    split_leaf_at(s, t, mid);
}

// Max-heap on leaf size, ties to the lower node (the heap keeps (size, -node) ordered).
void push_split(SubtreeScratch& s, uint32_t t) {
    if (s.tree[t].count < 2) return;
    s.heap.emplace_back(double(s.tree[t].count), ~t);
    std::push_heap(s.heap.begin(), s.heap.end());
}

// Splits the largest leaves until `leaves` reaches `target`.
bool split_up(SubtreeScratch& s, uint32_t& leaves, uint32_t target) {
    s.heap.clear();
    for (uint32_t t = 0; t < s.tree.size(); ++t)
        if (s.tree[t].is_leaf()) push_split(s, t);
    while (leaves < target) {
        if (s.heap.empty()) return false;
        std::pop_heap(s.heap.begin(), s.heap.end());
        const uint32_t t = ~s.heap.back().second;
        s.heap.pop_back();
        split_leaf_median(s, t);
        ++leaves;
        push_split(s, s.tree[t].first);
        push_split(s, s.tree[t].first + 1);
    }
    return true;
}

// The subtree built alone over its primitives' current boxes, then given exactly `target`
// leaves, none of which crosses from one run of prim slots into another.
bool build_local(std::span<const Aabb> prim_boxes, uint32_t target, const BuildOptions& options,
                 BuildWorkspace& workspace, SubtreeScratch& s) {
    s.boxes.resize(s.ids.size());
    for (size_t p = 0; p < s.ids.size(); ++p) s.boxes[p] = prim_boxes[s.ids[p]];
    build_bvh(s.boxes, options, workspace, s.local);
    s.tree.assign(s.local.nodes.begin(), s.local.nodes.end());
    s.order.assign(s.local.prims.begin(), s.local.prims.end());
    s.parent.assign(s.tree.size(), 0);
    uint32_t leaves = 0;
    for (uint32_t t = 0; t < s.tree.size(); ++t) {
        if (s.tree[t].is_leaf()) {
            ++leaves;
        } else {
            s.parent[s.tree[t].first] = s.parent[s.tree[t].first + 1] = t;
        }
    }
    leaves += split_straddlers(s);
    if (leaves > target) return merge_down(s, leaves, target);
    return split_up(s, leaves, target);
}

// Writes the local tree into the subtree's nodes (root `root`, descendants from `lo`) and prim
// slots, laid out as the builder lays out a tree: a node's children at its descendants' start,
// the left child's descendants next, then the right child's.
void lay_out(Bvh& bvh, uint32_t root, uint32_t lo, SubtreeScratch& s) {
    s.leaf_count.resize(s.tree.size());
    for (size_t t = s.tree.size(); t-- > 0;) {
        const Node& n = s.tree[t];
        s.leaf_count[t] = n.is_leaf() ? 1 : s.leaf_count[n.first] + s.leaf_count[n.first + 1];
    }
    s.place.assign({0, root, lo});
    while (!s.place.empty()) {
        const uint32_t desc = s.place.back(), slot = s.place[s.place.size() - 2],
                       t = s.place[s.place.size() - 3];
        s.place.resize(s.place.size() - 3);
        const Node& n = s.tree[t];
        Node& out = bvh.nodes[slot];
        if (n.is_leaf()) {
            out.first = slot_of(s, n.first);
            out.count = n.count;
            for (uint32_t k = 0; k < n.count; ++k)
                bvh.prims[out.first + k] = s.ids[s.order[n.first + k]];
            continue;
        }
        out.first = desc;
        out.count = 0;
        const uint32_t left_leaves = s.leaf_count[n.first];
        s.place.insert(s.place.end(), {n.first, desc, desc + 2});
        s.place.insert(s.place.end(), {n.first + 1, desc + 1, desc + 2 * left_leaves});
    }
}

// The unnormalised SAH cost of the local tree.
double local_cost(SubtreeScratch& s) {
    s.tree_cost.resize(s.tree.size());
    for (size_t t = s.tree.size(); t-- > 0;) {
        const Node& n = s.tree[t];
        const double a = n.box().area();
        s.tree_cost[t] =
            n.is_leaf() ? a * n.count : a + s.tree_cost[n.first] + s.tree_cost[n.first + 1];
    }
    return s.tree_cost[0];
}

// The rebuild of one subtree without its ancestors' boxes, kept only if its unnormalised SAH
// cost is below `to_beat`; returns its leaf count, 0 if it was left as it was.
uint32_t rebuild_in_place(Bvh& bvh, uint32_t root, std::span<const Aabb> prim_boxes,
                          const BuildOptions& options, BuildWorkspace& workspace, SubtreeScratch& s,
                          double to_beat) {
    if (root >= bvh.nodes.size()) return 0;
    const Node node = bvh.nodes[root];
    if (node.is_leaf() || node.first <= root) return 0;
    const uint32_t leaves = gather(bvh, root, s);
    if (leaves == 0 || !build_local(prim_boxes, leaves, options, workspace, s)) return 0;
    if (!(local_cost(s) < to_beat)) return 0;
    lay_out(bvh, root, node.first, s);
    for (uint32_t i = node.first + 2 * leaves - 2; i-- > node.first;)
        recompute_box(bvh, i, prim_boxes);
    recompute_box(bvh, root, prim_boxes);
    return leaves;
}

void check_growth(double growth) {
    if (!std::isfinite(growth) || growth < 1.0)
        throw InputError("partial rebuild growth " + std::to_string(growth) +
                         ": expected a finite number >= 1");
}

// The top-most degraded subtrees below the root that fit the budget, best first.
void find_candidates(const Bvh& bvh, double growth, uint32_t budget, SubtreeQuality& q) {
    q.candidates.clear();
    auto& stack = q.scratch.stack;
    stack.clear();
    if (bvh.nodes[0].is_leaf()) return;
    stack.assign({bvh.nodes[0].first, bvh.nodes[0].first + 1});
    while (!stack.empty()) {
        const uint32_t i = stack.back();
        stack.pop_back();
        const Node& n = bvh.nodes[i];
        if (n.is_leaf() || q.prims[i] < q.min_prims) continue;
        const float area = n.box().area();
        const double was = double(q.at_build[i]) * area;
        if (q.cost[i] > growth * was && q.prims[i] <= budget) {
            q.candidates.emplace_back(q.cost[i] - was, i);
        } else {
            stack.push_back(n.first);
            stack.push_back(n.first + 1);
        }
    }
    std::sort(q.candidates.begin(), q.candidates.end(), [](const auto& a, const auto& b) {
        return a.first > b.first || (a.first == b.first && a.second < b.second);
    });
}

// The cut below a top treelet: the largest nodes opened from the root down (ties to the lower
// index) until `units` nodes lie below the opened ones, or only leaves do; into s.ids, ascending.
// Returns the opened nodes' summed area: the old top's share of the unnormalised SAH cost.
double choose_units(const Bvh& bvh, uint32_t units, const SubtreeQuality& q, SubtreeScratch& s) {
    double opened = 0;
    s.heap.assign({{double(q.prims[0]), ~0u}});
    s.ids.clear();  // leaves reached, which cannot open
    while (!s.heap.empty() && s.heap.size() + s.ids.size() < units) {
        std::pop_heap(s.heap.begin(), s.heap.end());
        const uint32_t i = ~s.heap.back().second;
        s.heap.pop_back();
        const Node& n = bvh.nodes[i];
        if (n.is_leaf()) {
            s.ids.push_back(i);
            continue;
        }
        opened += n.box().area();
        for (uint32_t c : {n.first, n.first + 1}) {
            s.heap.emplace_back(double(q.prims[c]), ~c);
            std::push_heap(s.heap.begin(), s.heap.end());
        }
    }
    for (const auto& h : s.heap) s.ids.push_back(~h.second);
    std::sort(s.ids.begin(), s.ids.end());
    return opened;
}

// Copies the subtree that was at `from` (root and descendant range, from s.old_nodes) to root
// `slot` and descendants from `desc`; its leaves keep their prim slots.
void move_unit(Bvh& bvh, uint32_t from, uint32_t slot, uint32_t desc, SubtreeQuality& q,
               bool with_quality) {
    const SubtreeScratch& s = q.scratch;
    Node root = s.old_nodes[from];
    if (with_quality) q.at_build[slot] = s.old_quality[from];
    if (root.is_leaf()) {
        bvh.nodes[slot] = root;
        return;
    }
    const uint32_t lo = root.first, size = 2 * q.leaves[from] - 2;
    root.first = desc;
    bvh.nodes[slot] = root;
    for (uint32_t k = 0; k < size; ++k) {
        Node n = s.old_nodes[lo + k];
        if (!n.is_leaf()) n.first = n.first - lo + desc;
        bvh.nodes[desc + k] = n;
        if (with_quality) q.at_build[desc + k] = s.old_quality[lo + k];
    }
}

// Lays the top treelet (s.local over the units s.ids) out from the root, each unit moved whole
// to where its leaf lands; the top's own slots go into s.path.
void lay_out_top(Bvh& bvh, SubtreeQuality& q, bool with_quality) {
    SubtreeScratch& s = q.scratch;
    const std::vector<Node>& top = s.local.nodes;
    s.leaf_count.resize(top.size());
    for (size_t t = top.size(); t-- > 0;)
        s.leaf_count[t] = top[t].is_leaf()
                              ? q.leaves[s.ids[s.local.prims[top[t].first]]]
                              : s.leaf_count[top[t].first] + s.leaf_count[top[t].first + 1];
    s.path.clear();
    s.place.assign({0, 0, 1});
    while (!s.place.empty()) {
        const uint32_t desc = s.place.back(), slot = s.place[s.place.size() - 2],
                       t = s.place[s.place.size() - 3];
        s.place.resize(s.place.size() - 3);
        const Node& n = top[t];
        if (n.is_leaf()) {
            move_unit(bvh, s.ids[s.local.prims[n.first]], slot, desc, q, with_quality);
            continue;
        }
        bvh.nodes[slot].first = desc;
        bvh.nodes[slot].count = 0;
        s.path.push_back(slot);
        s.place.insert(s.place.end(), {n.first, desc, desc + 2});
        s.place.insert(s.place.end(), {n.first + 1, desc + 1, desc + 2 * s.leaf_count[n.first]});
    }
}

// The new top's quality at build: its own nodes fresh, the units below it as they were built,
// so that a unit that was degraded still counts as degraded from the nodes above it. The top's
// slots are in s.path, deepest first; q.cost holds their build-time cost afterwards.
void record_top(const Bvh& bvh, SubtreeQuality& q) {
    const std::vector<uint32_t>& top = q.scratch.path;
    auto built = [&](uint32_t c) {
        if (std::binary_search(top.begin(), top.end(), c, std::greater<>())) return q.cost[c];
        return double(q.at_build[c]) * double(bvh.nodes[c].box().area());
    };
    for (uint32_t slot : top) {
        const Node& n = bvh.nodes[slot];
        const double area = n.box().area();
        q.cost[slot] = area + built(n.first) + built(n.first + 1);
        q.at_build[slot] = quality_ratio(q.cost[slot], float(area));
    }
}

// The candidates tried this call, best first while they fit the budget (an attempt costs its
// build even when it is not kept), into q.chosen; their ancestors into q.ancestors.
void choose_within_budget(const Bvh& bvh, uint32_t budget, SubtreeQuality& q) {
    q.chosen.clear();
    q.ancestors.clear();
    uint32_t spent = 0;
    for (const auto& candidate : q.candidates) {
        const uint32_t root = candidate.second;
        if (spent + q.prims[root] > budget || !find_path(bvh, root, q.scratch.path)) continue;
        spent += q.prims[root];
        q.chosen.push_back(root);
        q.ancestors.insert(q.ancestors.end(), q.scratch.path.begin(), q.scratch.path.end());
    }
}

// Rebuilds the chosen subtrees, several at once: they are disjoint (none is inside another), so
// each writes only its own nodes, prim slots and quality entries, and what each computes does
// not depend on the others or on which thread's workspace it uses.
void rebuild_chosen(Bvh& bvh, std::span<const Aabb> prim_boxes, const BuildOptions& options,
                    BuildWorkspace& workspace, SubtreeQuality& q) {
    q.chosen_leaves.assign(q.chosen.size(), 0);
    auto one = [&](size_t k, BuildWorkspace& ws, SubtreeScratch& s) {
        const uint32_t root = q.chosen[k], lo = bvh.nodes[root].first;
        const uint32_t leaves =
            rebuild_in_place(bvh, root, prim_boxes, options, ws, s, q.cost[root]);
        if (leaves > 0) record_range(bvh, root, lo, lo + 2 * leaves - 2, q);
        q.chosen_leaves[k] = leaves;
    };
    if (q.chosen.size() == 1) return one(0, workspace, q.scratch);
    if (!q.workers.each)
        q.workers.each = std::make_unique<tbb::enumerable_thread_specific<SubtreeWorker>>();
    tbb::parallel_for(tbb::blocked_range<size_t>(0, q.chosen.size(), 1),
                      [&](const tbb::blocked_range<size_t>& r) {
                          SubtreeWorker& w = q.workers.each->local();
                          for (size_t k = r.begin(); k < r.end(); ++k)
                              one(k, w.workspace, w.scratch);
                      });
}

}  // namespace

void record_subtree_quality(const Bvh& bvh, SubtreeQuality& q) {
    sweep_all(bvh, q);
    q.at_build.resize(bvh.nodes.size());
    for (size_t i = 0; i < bvh.nodes.size(); ++i)
        q.at_build[i] = quality_ratio(q.cost[i], bvh.nodes[i].box().area());
}

bool rebuild_subtree(Bvh& bvh, uint32_t root, std::span<const Aabb> prim_boxes,
                     const BuildOptions& options, BuildWorkspace& workspace,
                     SubtreeScratch& scratch) {
    check_build_options(options);
    if (root >= bvh.nodes.size() || !find_path(bvh, root, scratch.path)) return false;
    const double any = std::numeric_limits<double>::infinity();
    if (rebuild_in_place(bvh, root, prim_boxes, options, workspace, scratch, any) == 0)
        return false;
    for (size_t k = scratch.path.size(); k-- > 0;) recompute_box(bvh, scratch.path[k], prim_boxes);
    return true;
}

uint32_t rebuild_top_treelet(Bvh& bvh, uint32_t units, BuildWorkspace& workspace,
                             SubtreeQuality& q) {
    if (bvh.empty() || bvh.nodes[0].is_leaf() || units == 0) return 0;
    sweep_all(bvh, q);
    SubtreeScratch& s = q.scratch;
    const double old_top = choose_units(bvh, std::max(units, 2u), q, s);
    s.boxes.resize(s.ids.size());
    for (size_t k = 0; k < s.ids.size(); ++k) s.boxes[k] = bvh.nodes[s.ids[k]].box();
    BuildOptions one_a_leaf;  // every leaf of the treelet one unit: exactly as many leaves
    one_a_leaf.leaf_size = 1;
    build_bvh(s.boxes, one_a_leaf, workspace, s.local);
    const bool with_quality = q.at_build.size() == bvh.nodes.size();
    s.old_nodes.assign(bvh.nodes.begin(), bvh.nodes.end());
    if (with_quality) s.old_quality.assign(q.at_build.begin(), q.at_build.end());
    lay_out_top(bvh, q, with_quality);
    // Deepest first, so that every child's box is final before its parent's.
    std::sort(s.path.begin(), s.path.end(), std::greater<>());
    double new_top = 0;
    for (uint32_t slot : s.path) {
        Node& n = bvh.nodes[slot];
        Aabb box = bvh.nodes[n.first].box();
        box.grow(bvh.nodes[n.first + 1].box());
        n.set_box(box);
        new_top += box.area();
    }
    // The units' own costs are unchanged, so the tree's SAH cost changes by the top's alone:
    // the SAH over units counts a unit of many primitives as one and can lose to the old top.
    if (new_top >= old_top) {
        bvh.nodes.assign(s.old_nodes.begin(), s.old_nodes.end());
        if (with_quality) q.at_build.assign(s.old_quality.begin(), s.old_quality.end());
        sweep_all(bvh, q);
        return 0;
    }
    sweep_all(bvh, q);
    if (with_quality) record_top(bvh, q);
    return uint32_t(s.ids.size());
}

SubtreeRebuildStats rebuild_degraded_subtrees(Bvh& bvh, std::span<const Aabb> prim_boxes,
                                              double growth, const BuildOptions& options,
                                              BuildWorkspace& workspace, SubtreeQuality& q) {
    check_growth(growth);
    check_build_options(options);
    SubtreeRebuildStats stats;
    q.rebuilt.clear();
    if (bvh.empty()) return stats;
    if (q.at_build.size() != bvh.nodes.size()) {
        record_subtree_quality(bvh, q);
        return stats;
    }
    sweep_all(bvh, q);
    const bool top_degraded =
        q.cost[0] > growth * double(q.at_build[0]) * double(bvh.nodes[0].box().area());
    const uint32_t budget = uint32_t(q.max_share * double(bvh.prims.size()));
    find_candidates(bvh, growth, budget, q);
    choose_within_budget(bvh, budget, q);
    stats.cost_before = stats.cost_after = q.cost[0];
    for (uint32_t root : q.chosen) stats.cost_after -= q.cost[root];
    rebuild_chosen(bvh, prim_boxes, options, workspace, q);
    // A rebuilt subtree's root keeps its box, so its ancestors' areas do not change: the tree's
    // cost changes by its roots' alone, which record_range swept anew.
    for (size_t k = 0; k < q.chosen.size(); ++k) {
        stats.cost_after += q.cost[q.chosen[k]];
        if (q.chosen_leaves[k] == 0) continue;
        ++stats.subtrees;
        stats.prims += q.prims[q.chosen[k]];
        q.rebuilt.push_back(q.chosen[k]);
    }
    // Deepest first: children come after their parents, so a higher index is never an ancestor
    // of a lower one.
    std::sort(q.ancestors.begin(), q.ancestors.end(), std::greater<>());
    q.ancestors.erase(std::unique(q.ancestors.begin(), q.ancestors.end()), q.ancestors.end());
    for (uint32_t a : q.ancestors) recompute_box(bvh, a, prim_boxes);
    if (top_degraded) stats.top_units = rebuild_top_treelet(bvh, q.top_units, workspace, q);
    if (stats.top_units > 0) stats.cost_after = q.cost[0];
    return stats;
}

}  // namespace dr
