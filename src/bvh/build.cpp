#include "bvh/build.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_scan.h>

#include <algorithm>
#include <array>
#include <functional>
#include <limits>
#include <memory>

#include "base/huge_pages.h"

#include "geom/mesh.h"

namespace dr {

namespace {

// Below this many primitives a subtree is built on one thread; above, the two children of a node
// are built in parallel and per-node passes are split over threads.
constexpr uint32_t kParallelGrain = 16384;
constexpr int kMaxBins = 256;
// Past this depth nodes split at the object median, which halves the count each level; so no tree
// is deeper than 64 + 32 levels and traversal's fixed stack (kTraversalStack) always suffices.
constexpr int kHeuristicDepth = 64;

// The same expression as Aabb::center(), so that a centroid is the same float wherever computed.
glm::vec3 centroid(const PrimRef& r) {
    return 0.5f * (r.min + r.max);
}

struct RangeBounds {
    Aabb box;       // union of the primitive boxes
    Aabb centroid;  // bounds of the centroids: what chooses the split planes
    void grow(const PrimRef& r) {
        box.min = glm::min(box.min, r.min);
        box.max = glm::max(box.max, r.max);
        centroid.grow(dr::centroid(r));
    }
    void grow(const RangeBounds& o) {
        box.grow(o.box);
        centroid.grow(o.centroid);
    }
};

// Maps a centroid coordinate to its bin on each axis. An axis without extent cannot be split and
// gets scale 0 (everything in bin 0). The float is clamped before conversion, so huge or NaN
// products (a subnormal extent makes the scale infinite) still give a bin in range.
struct BinMap {
    glm::vec3 lo, scale;
    float last;  // bins - 1
    BinMap(const Aabb& centroid_box, int bins) : lo(centroid_box.min), last(float(bins - 1)) {
        const glm::vec3 e = centroid_box.extent();
        for (int a = 0; a < 3; ++a) scale[a] = e[a] > 0.f ? float(bins) / e[a] : 0.f;
    }
    int bin(int axis, float c) const {
        return int(std::min(std::max(0.f, (c - lo[axis]) * scale[axis]), last));
    }
};

// A bin's box and primitive count. No initialisers: a node clears only the bins it uses.
struct Bin {
    glm::vec3 lo, hi;
    uint32_t count;
};

struct Bins {
    int size = 0;  // bins per axis in use
    Bin axis[3][kMaxBins];

    void clear(int bins) {
        size = bins;
        for (auto& a : axis)
            for (int k = 0; k < bins; ++k)
                a[k] = {glm::vec3(std::numeric_limits<float>::infinity()),
                        glm::vec3(-std::numeric_limits<float>::infinity()), 0};
    }
    // One pass over the primitives bins all three axes.
    void add(const PrimRef* r, const PrimRef* end, const BinMap& map) {
        for (; r != end; ++r) {
            const glm::vec3 c = centroid(*r);
            for (int a = 0; a < 3; ++a) {
                Bin& b = axis[a][map.bin(a, c[a])];
                b.lo = glm::min(b.lo, r->min);
                b.hi = glm::max(b.hi, r->max);
                ++b.count;
            }
        }
    }
    void merge(const Bins& o) {
        for (int a = 0; a < 3; ++a)
            for (int k = 0; k < size; ++k) {
                Bin& b = axis[a][k];
                b.lo = glm::min(b.lo, o.axis[a][k].lo);
                b.hi = glm::max(b.hi, o.axis[a][k].hi);
                b.count += o.axis[a][k].count;
            }
    }
};

struct Split {
    int axis = -1;
    int bin = 0;  // primitives in bins 0..bin go left
    float cost = std::numeric_limits<float>::infinity();
};

// The plane minimising a1*n1 + a2*n2 over the axes that have extent.
Split best_split(const Bins& bins, const Aabb& centroid_box) {
    const int nb = bins.size;
    Split best;
    std::array<float, kMaxBins> right_cost;
    for (int axis = 0; axis < 3; ++axis) {
        if (centroid_box.extent()[axis] <= 0.f) continue;
        const Bin* b = bins.axis[axis];
        Aabb acc;
        uint32_t count = 0;
        for (int k = nb - 1; k > 0; --k) {  // right side of plane k: bins k..nb-1
            acc.grow(Aabb{b[k].lo, b[k].hi});
            count += b[k].count;
            right_cost[k] = count ? acc.area() * float(count) : -1.f;
        }
        acc = Aabb{};
        count = 0;
        for (int k = 0; k < nb - 1; ++k) {  // left side: bins 0..k
            acc.grow(Aabb{b[k].lo, b[k].hi});
            count += b[k].count;
            if (count == 0 || right_cost[k + 1] < 0.f) continue;
            const float cost = acc.area() * float(count) + right_cost[k + 1];
            if (cost < best.cost) best = {axis, k, cost};
        }
    }
    return best;
}

class Builder {
  public:
    Builder(std::span<const Aabb> boxes, const BuildOptions& opt, BuildWorkspace& ws)
        : opt_(opt), ws_(ws) {
        const uint32_t n = uint32_t(boxes.size());
        resize_on_huge_pages(ws.refs, n);
        // A binary tree over n >= 1 leaves has at most 2n - 1 nodes. Every subtree gets a fixed
        // slot range up front, so parallel subtrees never share a counter and the layout does
        // not depend on scheduling; unused slots are squeezed out afterwards.
        resize_on_huge_pages(ws.slots, 2 * size_t(n) - 1);
        resize_on_huge_pages(ws.used, ws.slots.size());
        resize_on_huge_pages(ws.remap, ws.slots.size());
        refs_ = ws.refs.data();
        root_ = tbb::parallel_reduce(
            tbb::blocked_range<uint32_t>(0, n, kParallelGrain / 4), RangeBounds{},
            [&](const tbb::blocked_range<uint32_t>& r, RangeBounds acc) {
                for (uint32_t i = r.begin(); i < r.end(); ++i) {
                    refs_[i] = {boxes[i].min, i, boxes[i].max, 0};
                    acc.grow(refs_[i]);
                }
                const size_t slot_end = std::min(2 * size_t(r.end()), ws.used.size());
                std::fill(ws.used.begin() + 2 * r.begin(), ws.used.begin() + slot_end, 0);
                return acc;
            },
            [](RangeBounds a, const RangeBounds& b) {
                a.grow(b);
                return a;
            });
    }

    void run(Bvh& out) {
        build(0, 1, 0, uint32_t(ws_.refs.size()), 0, root_, nullptr);
        compact(out);
    }

  private:
    RangeBounds bounds_of(uint32_t begin, uint32_t end) const {
        auto serial = [&](uint32_t b, uint32_t e) {
            RangeBounds r;
            for (uint32_t i = b; i < e; ++i) r.grow(refs_[i]);
            return r;
        };
        if (end - begin < kParallelGrain) return serial(begin, end);
        return tbb::parallel_reduce(
            tbb::blocked_range<uint32_t>(begin, end, kParallelGrain / 4), RangeBounds{},
            [&](const tbb::blocked_range<uint32_t>& r, RangeBounds acc) {
                acc.grow(serial(r.begin(), r.end()));
                return acc;
            },
            [](RangeBounds a, const RangeBounds& b) {
                a.grow(b);
                return a;
            });
    }

    // Recursion with explicit slots: `slot` holds this node, its descendants fill
    // [desc, desc + 2n - 2). `rb` is the range's bounds, found by the parent's partition.
    // `scratch` holds a serial subtree's bins (null until the subtree is small enough to be one).
    void build(uint32_t slot, uint32_t desc, uint32_t begin, uint32_t end, int depth,
               const RangeBounds& rb, Bins* scratch) {
        const uint32_t n = end - begin;
        Node& node = ws_.slots[slot];
        node.set_box(rb.box);
        ws_.used[slot] = 1;
        if (n <= uint32_t(opt_.leaf_size)) {
            node.first = begin;
            node.count = n;
            return;
        }
        std::unique_ptr<Bins> own;
        if (!scratch && n < kParallelGrain && opt_.strategy == SplitStrategy::sah) {
            own = std::make_unique<Bins>();
            scratch = own.get();
        }
        RangeBounds left, right;
        const uint32_t mid = partition(begin, end, depth, rb.centroid, scratch, left, right);
        node.first = desc;
        node.count = 0;
        const uint32_t nl = mid - begin;
        if (n >= kParallelGrain)
            tbb::parallel_invoke(
                [&] { build(desc, desc + 2, begin, mid, depth + 1, left, nullptr); },
                [&] { build(desc + 1, desc + 2 * nl, mid, end, depth + 1, right, nullptr); });
        else {
            build(desc, desc + 2, begin, mid, depth + 1, left, scratch);
            build(desc + 1, desc + 2 * nl, mid, end, depth + 1, right, scratch);
        }
    }

    // Reorders refs [begin, end) into two non-empty groups, returns where the second starts and
    // fills in the bounds of each. `scratch`: bins for a small range (a big one bins in parallel).
    uint32_t partition(uint32_t begin, uint32_t end, int depth, const Aabb& centroid_box,
                       Bins* scratch, RangeBounds& left, RangeBounds& right) {
        const int axis = centroid_box.longest_axis();
        uint32_t cut = begin;
        if (depth < kHeuristicDepth && centroid_box.extent()[axis] > 0.f) {
            if (opt_.strategy == SplitStrategy::midpoint) {
                const float plane = centroid_box.center()[axis];
                cut = partition_by(begin, end, left, right,
                                   [&](const PrimRef& r) { return centroid(r)[axis] < plane; });
            } else {
                const BinMap map(centroid_box, opt_.sah_bins);
                const Split s = sah_split(begin, end, map, centroid_box, scratch);
                if (s.axis >= 0)
                    cut = partition_by(begin, end, left, right, [&](const PrimRef& r) {
                        return map.bin(s.axis, centroid(r)[s.axis]) <= s.bin;
                    });
            }
        }
        // Rounding can leave a side empty (a plane at the very edge of the centroid bounds):
        // fall back to the object median so that each side gets at least one primitive.
        if (cut == begin || cut == end) {
            cut = median_split(begin, end, axis);
            left = bounds_of(begin, cut);
            right = bounds_of(cut, end);
        }
        return cut;
    }

    Split sah_split(uint32_t begin, uint32_t end, const BinMap& map, const Aabb& centroid_box,
                    Bins* scratch) const {
        const int nb = opt_.sah_bins;
        if (scratch) {
            scratch->clear(nb);
            scratch->add(refs_ + begin, refs_ + end, map);
            return best_split(*scratch, centroid_box);
        }
        ParallelBins body(refs_, map, nb);
        tbb::parallel_reduce(tbb::blocked_range<uint32_t>(begin, end, kParallelGrain / 2), body);
        return best_split(*body.bins, centroid_box);
    }

    // Bins over a big range, split among threads. Bins merge by min, max and integer sums, so
    // any grouping of the range gives the same bins.
    struct ParallelBins {
        const PrimRef* refs;
        const BinMap& map;
        int nb;
        std::unique_ptr<Bins> bins = std::make_unique<Bins>();

        ParallelBins(const PrimRef* r, const BinMap& m, int n) : refs(r), map(m), nb(n) {
            bins->clear(nb);
        }
        ParallelBins(ParallelBins& o, tbb::split) : ParallelBins(o.refs, o.map, o.nb) {}
        void operator()(const tbb::blocked_range<uint32_t>& r) {
            bins->add(refs + r.begin(), refs + r.end(), map);
        }
        void join(const ParallelBins& o) { bins->merge(*o.bins); }
    };

    // In-place partition that also gathers each side's bounds, so that children need no pass of
    // their own to find them.
    template <class GoesLeft>
    uint32_t partition_by(uint32_t begin, uint32_t end, RangeBounds& left, RangeBounds& right,
                          GoesLeft&& goes_left) {
        PrimRef* l = refs_ + begin;
        PrimRef* r = refs_ + end;
        left = right = RangeBounds{};
        for (;;) {
            while (l < r && goes_left(*l)) left.grow(*l++);
            while (l < r && !goes_left(r[-1])) right.grow(*--r);
            if (l == r) break;
            std::swap(*l, r[-1]);
            left.grow(*l++);
            right.grow(*--r);
        }
        return uint32_t(l - refs_);
    }

    // The object median along `axis`, ties broken by primitive id, so that even identical
    // centroids split and the build terminates.
    uint32_t median_split(uint32_t begin, uint32_t end, int axis) {
        const uint32_t mid = begin + (end - begin) / 2;
        std::nth_element(refs_ + begin, refs_ + mid, refs_ + end,
                         [&](const PrimRef& a, const PrimRef& b) {
                             const float ca = centroid(a)[axis], cb = centroid(b)[axis];
                             return ca < cb || (ca == cb && a.id < b.id);
                         });
        return mid;
    }

    // Squeezes out the unused slots, keeping the order (so children stay after parents and
    // subtrees stay contiguous), and writes the tree into `out`.
    void compact(Bvh& out) const {
        const size_t slots = ws_.slots.size();
        const uint8_t* used = ws_.used.data();
        uint32_t* remap = ws_.remap.data();
        const uint32_t count = tbb::parallel_scan(
            tbb::blocked_range<size_t>(0, slots, 1 << 16), uint32_t(0),
            [&](const tbb::blocked_range<size_t>& r, uint32_t sum, bool final) {
                for (size_t i = r.begin(); i < r.end(); ++i) {
                    if (final) remap[i] = sum;
                    sum += used[i];
                }
                return sum;
            },
            std::plus<uint32_t>());
        out.nodes.resize(count);  // reused storage: only a change in size touches memory
        Node* nodes = out.nodes.data();
        const Node* from = ws_.slots.data();
        tbb::parallel_for(tbb::blocked_range<size_t>(0, slots, 1 << 14),
                          [&](const tbb::blocked_range<size_t>& r) {
                              for (size_t i = r.begin(); i < r.end(); ++i) {
                                  if (!used[i]) continue;
                                  Node node = from[i];
                                  if (!node.is_leaf()) node.first = remap[node.first];
                                  nodes[remap[i]] = node;
                              }
                          });
        out.prims.resize(ws_.refs.size());
        uint32_t* prims = out.prims.data();
        tbb::parallel_for(tbb::blocked_range<size_t>(0, ws_.refs.size(), 1 << 14),
                          [&](const tbb::blocked_range<size_t>& r) {
                              for (size_t i = r.begin(); i < r.end(); ++i) prims[i] = refs_[i].id;
                          });
    }

    BuildOptions opt_;
    BuildWorkspace& ws_;
    PrimRef* refs_ = nullptr;
    RangeBounds root_;
};

}  // namespace

void check_build_options(const BuildOptions& o) {
    if (o.leaf_size < 1 || o.leaf_size > 255)
        throw InputError("leaf size " + std::to_string(o.leaf_size) + ": expected 1 to 255");
    if (o.sah_bins < 2 || o.sah_bins > kMaxBins)
        throw InputError("SAH bins " + std::to_string(o.sah_bins) + ": expected 2 to " +
                         std::to_string(kMaxBins));
}

SplitStrategy parse_split_strategy(const std::string& name) {
    if (name == "midpoint") return SplitStrategy::midpoint;
    if (name == "sah") return SplitStrategy::sah;
    throw InputError("builder '" + name + "': expected midpoint or sah");
}

const char* to_string(SplitStrategy s) {
    return s == SplitStrategy::sah ? "sah" : "midpoint";
}

void build_bvh(std::span<const Aabb> prim_boxes, const BuildOptions& options,
               BuildWorkspace& workspace, Bvh& out) {
    check_build_options(options);
    if (prim_boxes.empty()) {
        out.nodes.clear();
        out.prims.clear();
        return;
    }
    Builder(prim_boxes, options, workspace).run(out);
}

Bvh build_bvh(std::span<const Aabb> prim_boxes, const BuildOptions& options) {
    BuildWorkspace workspace;
    Bvh bvh;
    build_bvh(prim_boxes, options, workspace, bvh);
    return bvh;
}

}  // namespace dr
