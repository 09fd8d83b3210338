#include "bvh/build_temporal.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_scan.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "base/huge_pages.h"
#include "bvh/metrics.h"
#include "bvh/refit.h"
#include "geom/mesh.h"

namespace dr {

namespace {

// Ranges below this many primitives are built, binned and bounded on one thread.
constexpr uint32_t kSerialBelow = 16384;
// Past this depth every split is an object median, so no tree outgrows the traversal stack.
constexpr int kMedianDepth = 64;

Aabb box_of(const PrimRef& r) {
    return {r.min, r.max};
}

// A range of primitives: the union of its build-frame boxes and the bounds of their binning keys
// (the points whose bins choose the planes).
struct Range {
    Aabb box, centroids;
    void add(const PrimRef& r, const glm::vec3& key) {
        box.grow(box_of(r));
        centroids.grow(key);
    }
    void add(const Range& o) {
        box.grow(o.box);
        centroids.grow(o.centroids);
    }
};

// A centroid's bin on one axis. An axis without extent has scale 0. The float is clamped before
// conversion, NaN to bin 0 (the comparison is false), so every bin is in range.
struct BinIndex {
    glm::vec3 lo, scale{0.f};
    float last;
    BinIndex(const Aabb& centroids, int bins) : lo(centroids.min), last(float(bins - 1)) {
        const glm::vec3 e = centroids.extent();
        for (int a = 0; a < 3; ++a) scale[a] = e[a] > 0.f ? float(bins) / e[a] : 0.f;
    }
    int operator()(const glm::vec3& c, int axis) const {
        float f = (c[axis] - lo[axis]) * scale[axis];
        f = f > 0.f ? f : 0.f;
        return int(f < last ? f : last);
    }
};

// Per-axis bins holding one box per sample and a primitive count. Bins merge by min, max and
// integer sums, so any grouping of a range gives the same bins.
struct SampleBins {
    int bins = 0, samples = 0;
    std::vector<Aabb> boxes;         // [(axis * bins + bin) * samples + sample]
    std::vector<uint32_t> counts;    // [axis * bins + bin]
    std::vector<Aabb> sweep;         // per sample, while costing planes
    std::vector<double> right_cost;  // per bin, while costing planes

    void reset(int b, int s) {
        bins = b;
        samples = s;
        boxes.assign(size_t(3 * b * s), Aabb{});
        counts.assign(size_t(3 * b), 0);
    }
    Aabb* at(int axis, int bin) { return boxes.data() + size_t((axis * bins + bin) * samples); }
    // refs [r, end) with their motion records (Motion) from `motion` on.
    void add(const PrimRef* r, const PrimRef* end, const Aabb* motion, const BinIndex& index) {
        for (; r != end; ++r, motion += samples) {
            const glm::vec3 c = motion[0].min;
            const int k[3] = {index(c, 0), index(c, 1), index(c, 2)};
            for (int a = 0; a < 3; ++a) {
                ++counts[size_t(a * bins + k[a])];
                at(a, k[a])[0].grow(box_of(*r));
            }
            for (int s = 1; s < samples; ++s)
                for (int a = 0; a < 3; ++a) at(a, k[a])[s].grow(motion[s]);
        }
    }
    void merge(const SampleBins& o) {
        for (size_t i = 0; i < boxes.size(); ++i) boxes[i].grow(o.boxes[i]);
        for (size_t i = 0; i < counts.size(); ++i) counts[i] += o.counts[i];
    }
};

struct Split {
    int axis = -1;
    int bin = 0;  // bins 0..bin go left
    double cost = std::numeric_limits<double>::infinity();
};

// Sum over samples of weight[s] * area of sweep[s], after growing sweep by the bin's boxes.
double grow_and_cost(std::vector<Aabb>& sweep, const Aabb* bin, std::span<const double> weight) {
    double cost = 0;
    for (size_t s = 0; s < sweep.size(); ++s) {
        sweep[s].grow(bin[s]);
        cost += weight[s] * double(sweep[s].area());
    }
    return cost;
}

// The plane minimising the weighted sum over samples of a1*n1 + a2*n2, over axes with extent.
Split best_split(SampleBins& b, const Aabb& centroids, std::span<const double> weight) {
    const int nb = b.bins;
    Split best;
    b.right_cost.resize(size_t(nb));
    for (int axis = 0; axis < 3; ++axis) {
        if (centroids.extent()[axis] <= 0.f) continue;
        const uint32_t* counts = b.counts.data() + axis * nb;
        b.sweep.assign(size_t(b.samples), Aabb{});
        uint32_t n = 0;
        double cost = -1;  // nothing on this side yet
        for (int k = nb - 1; k > 0; --k) {
            if (counts[k]) {
                n += counts[k];
                cost = grow_and_cost(b.sweep, b.at(axis, k), weight) * double(n);
            }
            b.right_cost[size_t(k)] = cost;
        }
        b.sweep.assign(size_t(b.samples), Aabb{});
        n = 0;
        for (int k = 0; k < nb - 1; ++k) {
            if (counts[k]) {
                n += counts[k];
                cost = grow_and_cost(b.sweep, b.at(axis, k), weight) * double(n);
            }
            if (n == 0 || b.right_cost[size_t(k) + 1] < 0) continue;
            const double total = cost + b.right_cost[size_t(k) + 1];
            if (total < best.cost) best = {axis, k, total};
        }
    }
    return best;
}

// Each sample's weight: one over its root box's area, so every sample counts alike.
std::vector<double> sample_weights(std::span<const std::span<const Aabb>> frames, bool normalise) {
    std::vector<double> weight(frames.size());
    for (size_t s = 0; s < frames.size(); ++s) {
        const std::span<const Aabb> boxes = frames[s];
        const Aabb root = tbb::parallel_reduce(
            tbb::blocked_range<size_t>(0, boxes.size(), kSerialBelow), Aabb{},
            [&](const tbb::blocked_range<size_t>& r, Aabb acc) {
                for (size_t i = r.begin(); i < r.end(); ++i) acc.grow(boxes[i]);
                return acc;
            },
            [](Aabb a, const Aabb& b) {
                a.grow(b);
                return a;
            });
        const double area = double(root.area());
        weight[s] = normalise && area > 0 && std::isfinite(area) ? 1 / area : 1;
    }
    return weight;
}

class TemporalBuilder {
  public:
    TemporalBuilder(std::span<const std::span<const Aabb>> frames, const BuildOptions& opt,
                    const TemporalOptions& topt, BuildWorkspace& ws)
        : frames_(frames),
          opt_(opt),
          topt_(topt),
          ws_(ws),
          weight_(sample_weights(frames, topt.normalise)) {
        const std::span<const Aabb> boxes = frames[0];
        const uint32_t n = uint32_t(boxes.size());
        resize_on_huge_pages(ws.refs, n);
        // Every subtree owns a slot range fixed in advance (a binary tree over n leaves has at
        // most 2n - 1 nodes), so parallel subtrees share no counter and the layout does not
        // depend on scheduling; compact() squeezes the unused slots out.
        resize_on_huge_pages(ws.slots, 2 * size_t(n) - 1);
        resize_on_huge_pages(ws.used, ws.slots.size());
        resize_on_huge_pages(ws.remap, ws.slots.size());
        std::fill(ws.used.begin(), ws.used.end(), uint8_t(0));
        resize_on_huge_pages(ws.boxes, n * stride_);
        refs_ = ws.refs.data();
        motion_ = ws.boxes.data();
        tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, kSerialBelow),
                          [&](const tbb::blocked_range<uint32_t>& r) {
                              for (uint32_t i = r.begin(); i < r.end(); ++i) {
                                  refs_[i] = {boxes[i].min, i, boxes[i].max, 0};
                                  gather_motion(i, i);
                              }
                          });
        root_ = bounds(0, n);
    }

    void run(Bvh& out) {
        build(0, 1, 0, uint32_t(ws_.refs.size()), 0, root_, nullptr);
        compact(out);
    }

  private:
    // The motion record of the primitive at position i: its binning key in [0].min, then its
    // boxes on samples 1.. . Records move with their refs, so that binning reads memory in order
    // instead of looking every sample up by id.
    Aabb* motion(uint32_t i) const { return motion_ + size_t(i) * stride_; }
    glm::vec3 key(uint32_t i) const { return motion(i)[0].min; }
    void gather_motion(uint32_t i, uint32_t id) const {
        Aabb* m = motion(i);
        m[0].min = binning_key(id);
        for (size_t s = 1; s < stride_; ++s) m[s] = frames_[s][id];
    }

    Range bounds(uint32_t begin, uint32_t end) const {
        auto serial = [&](uint32_t b, uint32_t e, Range acc) {
            for (uint32_t i = b; i < e; ++i) acc.add(refs_[i], key(i));
            return acc;
        };
        if (end - begin < kSerialBelow) return serial(begin, end, Range{});
        return tbb::parallel_reduce(
            tbb::blocked_range<uint32_t>(begin, end, kSerialBelow / 4), Range{},
            [&](const tbb::blocked_range<uint32_t>& r, Range acc) {
                return serial(r.begin(), r.end(), acc);
            },
            [](Range a, const Range& b) {
                a.add(b);
                return a;
            });
    }

    // `slot` holds this node; its descendants fill [desc, desc + 2n - 2): the left child's at
    // desc + 2, the right child's after the left subtree's 2 * n_left - 2 slots. `scratch` is the
    // bins of a serial subtree, null above them.
    void build(uint32_t slot, uint32_t desc, uint32_t begin, uint32_t end, int depth,
               const Range& range, SampleBins* scratch) {
        const uint32_t n = end - begin;
        Node& node = ws_.slots[slot];
        node.set_box(range.box);
        ws_.used[slot] = 1;
        if (n <= uint32_t(opt_.leaf_size)) {
            node.first = begin;
            node.count = n;
            return;
        }
        std::unique_ptr<SampleBins> own;
        if (!scratch && n < kSerialBelow) {
            own = std::make_unique<SampleBins>();
            scratch = own.get();
        }
        Range left, right;
        const uint32_t mid = split(begin, end, depth, range.centroids, scratch, left, right);
        node.first = desc;
        node.count = 0;
        const uint32_t desc_right = desc + 2 * (mid - begin);
        auto build_left = [&] { build(desc, desc + 2, begin, mid, depth + 1, left, scratch); };
        auto build_right = [&] {
            build(desc + 1, desc_right, mid, end, depth + 1, right, scratch);
        };
        if (n >= kSerialBelow)
            tbb::parallel_invoke(build_left, build_right);
        else {
            build_left();
            build_right();
        }
    }

    // Reorders [begin, end) into two non-empty sides, returns where the right one starts and
    // gives each side's range.
    uint32_t split(uint32_t begin, uint32_t end, int depth, const Aabb& centroids,
                   SampleBins* scratch, Range& left, Range& right) {
        const int axis = centroids.longest_axis();
        uint32_t mid = begin;
        if (depth < kMedianDepth && centroids.extent()[axis] > 0.f) {
            const BinIndex index(centroids, opt_.sah_bins);
            const Split s = find_split(begin, end, index, centroids, scratch);
            if (s.axis >= 0)
                mid = partition(begin, end, left, right,
                                [&](const glm::vec3& c) { return index(c, s.axis) <= s.bin; });
        }
        // Equal centroids, or rounding that leaves a side empty: the object median.
        if (mid == begin || mid == end) {
            mid = median(begin, end, axis);
            left = bounds(begin, mid);
            right = bounds(mid, end);
        }
        return mid;
    }

    Split find_split(uint32_t begin, uint32_t end, const BinIndex& index, const Aabb& centroids,
                     SampleBins* scratch) const {
        const int samples = int(frames_.size());
        if (scratch) {
            scratch->reset(opt_.sah_bins, samples);
            scratch->add(refs_ + begin, refs_ + end, motion(begin), index);
            return best_split(*scratch, centroids, weight_);
        }
        ParallelBins body(*this, index);
        tbb::parallel_reduce(tbb::blocked_range<uint32_t>(begin, end, kSerialBelow / 2), body);
        return best_split(*body.bins, centroids, weight_);
    }

    struct ParallelBins {
        const TemporalBuilder& b;
        const BinIndex& index;
        std::unique_ptr<SampleBins> bins = std::make_unique<SampleBins>();

        ParallelBins(const TemporalBuilder& builder, const BinIndex& i) : b(builder), index(i) {
            bins->reset(b.opt_.sah_bins, int(b.frames_.size()));
        }
        ParallelBins(ParallelBins& o, tbb::split) : ParallelBins(o.b, o.index) {}
        void operator()(const tbb::blocked_range<uint32_t>& r) {
            bins->add(b.refs_ + r.begin(), b.refs_ + r.end(), b.motion(r.begin()), index);
        }
        void join(const ParallelBins& o) { bins->merge(*o.bins); }
    };

    // In-place partition by goes_left(centroid), gathering each side's range on the way.
    template <class GoesLeft>
    uint32_t partition(uint32_t begin, uint32_t end, Range& left, Range& right,
                       GoesLeft&& goes_left) {
        uint32_t l = begin, r = end;
        Range lo, hi;
        while (l < r) {
            const glm::vec3 k = key(l);
            if (goes_left(k)) {
                lo.add(refs_[l++], k);
            } else {
                --r;
                hi.add(refs_[l], k);
                std::swap(refs_[l], refs_[r]);
                std::swap_ranges(motion(l), motion(l) + stride_, motion(r));
            }
        }
        left = lo;
        right = hi;
        return l;
    }

    // The object median along `axis`, ties broken by id, so that equal centroids still split.
    uint32_t median(uint32_t begin, uint32_t end, int axis) {
        const uint32_t mid = begin + (end - begin) / 2;
        std::nth_element(refs_ + begin, refs_ + mid, refs_ + end,
                         [&](const PrimRef& a, const PrimRef& b) {
                             const float ca = binning_key(a.id)[axis];
                             const float cb = binning_key(b.id)[axis];
                             return ca < cb || (ca == cb && a.id < b.id);
                         });
        for (uint32_t i = begin; i < end; ++i) gather_motion(i, refs_[i].id);
        return mid;
    }

    // Drops the unused slots, keeping the order: children stay after parents and every
    // subtree's descendants stay one range.
    void compact(Bvh& out) const {
        const size_t slots = ws_.slots.size();
        const uint8_t* used = ws_.used.data();
        uint32_t* remap = ws_.remap.data();
        const uint32_t count = tbb::parallel_scan(
            tbb::blocked_range<size_t>(0, slots, size_t(1) << 16), uint32_t(0),
            [&](const tbb::blocked_range<size_t>& r, uint32_t sum, bool final) {
                for (size_t i = r.begin(); i < r.end(); ++i) {
                    if (final) remap[i] = sum;
                    sum += used[i];
                }
                return sum;
            },
            std::plus<uint32_t>());
        out.nodes.resize(count);
        out.prims.resize(ws_.refs.size());
        tbb::parallel_for(tbb::blocked_range<size_t>(0, slots, size_t(1) << 14),
                          [&](const tbb::blocked_range<size_t>& r) {
                              for (size_t i = r.begin(); i < r.end(); ++i) {
                                  if (!used[i]) continue;
                                  Node node = ws_.slots[i];
                                  if (!node.is_leaf()) node.first = remap[node.first];
                                  out.nodes[remap[i]] = node;
                              }
                          });
        tbb::parallel_for(tbb::blocked_range<size_t>(0, ws_.refs.size(), size_t(1) << 14),
                          [&](const tbb::blocked_range<size_t>& r) {
                              for (size_t i = r.begin(); i < r.end(); ++i)
                                  out.prims[i] = refs_[i].id;
                          });
    }

    // The build frame's centroid, or the mean of the samples' centroids: primitives that move
    // apart later fall in different bins even where they start together.
    glm::vec3 binning_key(uint32_t i) const {
        if (topt_.binning == TemporalBinning::build_frame) return frames_[0][i].center();
        glm::vec3 sum(0.f);
        for (const std::span<const Aabb>& f : frames_) sum += f[i].center();
        return sum / float(frames_.size());
    }

    std::span<const std::span<const Aabb>> frames_;
    BuildOptions opt_;
    TemporalOptions topt_;
    BuildWorkspace& ws_;
    std::vector<double> weight_;
    size_t stride_ = frames_.size();  // boxes per motion record
    PrimRef* refs_ = nullptr;
    Aabb* motion_ = nullptr;
    Range root_;
};

void check_frames(std::span<const std::span<const Aabb>> frames) {
    if (frames.empty()) throw InputError("temporal build: expected at least one sampled frame");
    if (frames.size() > kMaxTemporalSamples)
        throw InputError("temporal build: " + std::to_string(frames.size()) +
                         " sampled frames, expected at most " +
                         std::to_string(kMaxTemporalSamples));
    for (const std::span<const Aabb>& f : frames)
        if (f.size() != frames[0].size())
            throw InputError("temporal build: sampled frames of unequal primitive counts");
}

}  // namespace

void build_temporal_bvh(std::span<const std::span<const Aabb>> frames, const BuildOptions& options,
                        BuildWorkspace& workspace, Bvh& out, const TemporalOptions& temporal) {
    check_build_options(options);
    check_frames(frames);
    if (frames[0].empty()) {
        out.nodes.clear();
        out.prims.clear();
        return;
    }
    TemporalBuilder(frames, options, temporal, workspace).run(out);
}

double sah_cost_refit_to(const Bvh& bvh, std::span<const Aabb> prim_boxes) {
    Bvh copy = bvh;
    refit_with_leaf_bounds(copy, [&](std::span<const uint32_t> ids, size_t) {
        Aabb box;
        for (uint32_t i : ids) box.grow(prim_boxes[i]);
        return box;
    });
    return compute_metrics(copy).sah_cost;
}

}  // namespace dr
