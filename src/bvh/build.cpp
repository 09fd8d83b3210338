#include "bvh/build.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <array>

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

struct RangeBounds {
    Aabb box;       // union of the primitive boxes
    Aabb centroid;  // bounds of the centroids: what chooses the split planes
    void grow(const RangeBounds& o) {
        box.grow(o.box);
        centroid.grow(o.centroid);
    }
};

struct Bin {
    Aabb box;
    uint32_t count = 0;
};

struct Split {
    int axis = -1;
    int bin = 0;  // primitives in bins 0..bin go left
    float cost = std::numeric_limits<float>::infinity();
};

class Builder {
  public:
    Builder(std::span<const Aabb> boxes, const BuildOptions& opt) : boxes_(boxes), opt_(opt) {
        const uint32_t n = uint32_t(boxes.size());
        centroids_.resize(n);
        prims_.resize(n);
        tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) {
            centroids_[i] = boxes[i].center();
            prims_[i] = i;
        });
        // A binary tree over n >= 1 leaves has at most 2n - 1 nodes. Every subtree gets a fixed
        // slot range up front, so parallel subtrees never share a counter and the layout does
        // not depend on scheduling; unused slots are squeezed out afterwards.
        slots_.resize(2 * size_t(n) - 1);
        used_.assign(slots_.size(), 0);
    }

    Bvh run() {
        build(0, 1, 0, uint32_t(prims_.size()), 0);
        return compact();
    }

  private:
    RangeBounds bounds_of(uint32_t begin, uint32_t end) const {
        auto serial = [&](uint32_t b, uint32_t e) {
            RangeBounds r;
            for (uint32_t i = b; i < e; ++i) {
                r.box.grow(boxes_[prims_[i]]);
                r.centroid.grow(centroids_[prims_[i]]);
            }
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
    // [desc, desc + 2n - 2).
    void build(uint32_t slot, uint32_t desc, uint32_t begin, uint32_t end, int depth) {
        const uint32_t n = end - begin;
        const RangeBounds rb = bounds_of(begin, end);
        Node& node = slots_[slot];
        node.set_box(rb.box);
        used_[slot] = 1;
        if (n <= uint32_t(opt_.leaf_size)) {
            node.first = begin;
            node.count = n;
            return;
        }
        const uint32_t mid = depth < kHeuristicDepth
                                 ? partition(begin, end, rb.centroid)
                                 : median_split(begin, end, rb.centroid.longest_axis());
        node.first = desc;
        node.count = 0;
        const uint32_t nl = mid - begin;
        auto left = [&] { build(desc, desc + 2, begin, mid, depth + 1); };
        auto right = [&] { build(desc + 1, desc + 2 * nl, mid, end, depth + 1); };
        if (n >= kParallelGrain)
            tbb::parallel_invoke(left, right);
        else {
            left();
            right();
        }
    }

    // Reorders prims_[begin, end) into two non-empty groups and returns where the second starts.
    uint32_t partition(uint32_t begin, uint32_t end, const Aabb& centroid_box) {
        const int axis = centroid_box.longest_axis();
        if (centroid_box.extent()[axis] <= 0.f) return median_split(begin, end, axis);
        uint32_t* first = prims_.data() + begin;
        uint32_t* last = prims_.data() + end;
        uint32_t* cut;
        if (opt_.strategy == SplitStrategy::midpoint) {
            const float plane = centroid_box.center()[axis];
            cut = std::partition(first, last,
                                 [&](uint32_t p) { return centroids_[p][axis] < plane; });
        } else {
            const Split s = best_sah_split(begin, end, centroid_box);
            if (s.axis < 0) return median_split(begin, end, axis);
            const BinMap map(centroid_box, s.axis, opt_.sah_bins);
            cut = std::partition(
                first, last, [&](uint32_t p) { return map.bin(centroids_[p][s.axis]) <= s.bin; });
        }
        // Rounding can leave a side empty (a plane at the very edge of the centroid bounds):
        // fall back to the object median so that each side gets at least one primitive.
        if (cut == first || cut == last) return median_split(begin, end, axis);
        return uint32_t(cut - prims_.data());
    }

    // The object median along `axis`, ties broken by primitive id, so that even identical
    // centroids split and the build terminates.
    uint32_t median_split(uint32_t begin, uint32_t end, int axis) {
        const uint32_t mid = begin + (end - begin) / 2;
        std::nth_element(prims_.begin() + begin, prims_.begin() + mid, prims_.begin() + end,
                         [&](uint32_t a, uint32_t b) {
                             const float ca = centroids_[a][axis], cb = centroids_[b][axis];
                             return ca < cb || (ca == cb && a < b);
                         });
        return mid;
    }

    struct BinMap {
        float lo, scale;
        int bins;
        BinMap(const Aabb& cb, int axis, int nbins)
            : lo(cb.min[axis]), scale(float(nbins) / cb.extent()[axis]), bins(nbins) {}
        int bin(float c) const { return std::clamp(int((c - lo) * scale), 0, bins - 1); }
    };

    using Bins = std::array<std::array<Bin, kMaxBins>, 3>;

    void fill_bins(uint32_t begin, uint32_t end, const Aabb& cb, Bins& bins) const {
        const int nb = opt_.sah_bins;
        auto serial = [&](uint32_t b, uint32_t e, Bins& out) {
            for (int axis = 0; axis < 3; ++axis) {
                if (cb.extent()[axis] <= 0.f) continue;
                const BinMap map(cb, axis, nb);
                for (uint32_t i = b; i < e; ++i) {
                    const uint32_t p = prims_[i];
                    Bin& bin = out[axis][map.bin(centroids_[p][axis])];
                    bin.box.grow(boxes_[p]);
                    ++bin.count;
                }
            }
        };
        if (end - begin < kParallelGrain) return serial(begin, end, bins);
        auto merge = [nb](Bins& into, const Bins& from) {
            for (int a = 0; a < 3; ++a)
                for (int k = 0; k < nb; ++k) {
                    into[a][k].box.grow(from[a][k].box);
                    into[a][k].count += from[a][k].count;
                }
        };
        bins = tbb::parallel_reduce(
            tbb::blocked_range<uint32_t>(begin, end, kParallelGrain / 2), Bins{},
            [&](const tbb::blocked_range<uint32_t>& r, Bins acc) {
                Bins local{};
                serial(r.begin(), r.end(), local);
                merge(acc, local);
                return acc;
            },
            [&](Bins a, const Bins& b) {
                merge(a, b);
                return a;
            });
    }

    Split best_sah_split(uint32_t begin, uint32_t end, const Aabb& cb) const {
        const int nb = opt_.sah_bins;
        auto bins = std::make_unique<Bins>();
        fill_bins(begin, end, cb, *bins);
        Split best;
        std::array<float, kMaxBins> right_cost;
        for (int axis = 0; axis < 3; ++axis) {
            if (cb.extent()[axis] <= 0.f) continue;
            const auto& b = (*bins)[axis];
            Aabb acc;
            uint32_t count = 0;
            for (int k = nb - 1; k > 0; --k) {  // right side of plane k: bins k..nb-1
                acc.grow(b[k].box);
                count += b[k].count;
                right_cost[k] = count ? acc.area() * float(count) : -1.f;
            }
            acc = Aabb{};
            count = 0;
            for (int k = 0; k < nb - 1; ++k) {  // left side: bins 0..k
                acc.grow(b[k].box);
                count += b[k].count;
                if (count == 0 || right_cost[k + 1] < 0.f) continue;
                const float cost = acc.area() * float(count) + right_cost[k + 1];
                if (cost < best.cost) best = {axis, k, cost};
            }
        }
        return best;
    }

    Bvh compact() const {
        Bvh bvh;
        std::vector<uint32_t> remap(slots_.size());
        uint32_t count = 0;
        for (size_t i = 0; i < slots_.size(); ++i) {
            remap[i] = count;
            count += used_[i];
        }
        bvh.nodes.reserve(count);
        for (size_t i = 0; i < slots_.size(); ++i) {
            if (!used_[i]) continue;
            Node node = slots_[i];
            if (!node.is_leaf()) node.first = remap[node.first];
            bvh.nodes.push_back(node);
        }
        bvh.prims = prims_;
        return bvh;
    }

    std::span<const Aabb> boxes_;
    BuildOptions opt_;
    std::vector<glm::vec3> centroids_;
    std::vector<uint32_t> prims_;
    std::vector<Node> slots_;
    std::vector<uint8_t> used_;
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

Bvh build_bvh(std::span<const Aabb> prim_boxes, const BuildOptions& options) {
    check_build_options(options);
    if (prim_boxes.empty()) return {};
    return Builder(prim_boxes, options).run();
}

}  // namespace dr
