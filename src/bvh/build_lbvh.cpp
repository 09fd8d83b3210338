#include "bvh/build_lbvh.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_scan.h>

#include <algorithm>
#include <bit>
#include <cstdint>
#include <functional>
#include <limits>

#include "base/huge_pages.h"

namespace dr {

namespace {

// 10 bits per axis: a 1024^3 grid over the centroid bounds. Primitives sharing a cell split at
// the middle of their run (ids ascending), so a tree is at most 30 + 32 levels deep.
constexpr int kAxisBits = 10;
constexpr double kCells = double(1u << kAxisBits);
constexpr int kDigitBits = 10;
constexpr uint32_t kDigits = 1u << kDigitBits;
constexpr int kPasses = 3 * kAxisBits / kDigitBits;
// A key is (code << 32 | id); the sort looks at the code only and is stable, and the keys start
// in id order, so equal codes stay in id order: the order depends on the boxes alone.
constexpr int kCodeShift = 32;
constexpr size_t kSortBlock = size_t(1) << 16;
// Below this many primitives a subtree is built on one thread.
constexpr uint32_t kParallelGrain = 4096;

// Spreads the low 10 bits of x to every third bit.
uint32_t spread_bits(uint32_t x) {
    x &= 0x3ffu;
    x = (x | (x << 16)) & 0x030000ffu;
    x = (x | (x << 8)) & 0x0300f00fu;
    x = (x | (x << 4)) & 0x030c30c3u;
    x = (x | (x << 2)) & 0x09249249u;
    return x;
}

// Centroids in double: the sum of two floats never overflows there, so boxes near the float
// maximum still get distinct cells.
glm::dvec3 centroid(const Aabb& b) {
    return 0.5 * (glm::dvec3(b.min) + glm::dvec3(b.max));
}

struct CentroidBounds {
    glm::dvec3 lo{std::numeric_limits<double>::infinity()};
    glm::dvec3 hi{-std::numeric_limits<double>::infinity()};
};

CentroidBounds centroid_bounds(std::span<const Aabb> boxes) {
    return tbb::parallel_reduce(
        tbb::blocked_range<size_t>(0, boxes.size(), kSortBlock / 4), CentroidBounds{},
        [&](const tbb::blocked_range<size_t>& r, CentroidBounds acc) {
            for (size_t i = r.begin(); i < r.end(); ++i) {
                const glm::dvec3 c = centroid(boxes[i]);
                acc.lo = glm::min(acc.lo, c);
                acc.hi = glm::max(acc.hi, c);
            }
            return acc;
        },
        [](CentroidBounds a, const CentroidBounds& b) {
            a.lo = glm::min(a.lo, b.lo);
            a.hi = glm::max(a.hi, b.hi);
            return a;
        });
}

// Maps a centroid to its grid cell. One scale for all three axes keeps the cells cubes, so a
// flat scene is not cut into slabs. An axis without extent gives cell 0; the clamp also catches
// what rounding puts one past the last cell.
struct Quantizer {
    glm::dvec3 lo;
    double scale = 0;
    explicit Quantizer(const CentroidBounds& b) : lo(b.lo) {
        const glm::dvec3 e = b.hi - b.lo;
        const double longest = std::max({e.x, e.y, e.z});
        if (longest > 0) scale = kCells / longest;
    }
    uint32_t cell(double c, int axis) const {
        const double q = (c - lo[axis]) * scale;
        return q >= kCells - 1 ? uint32_t(kCells - 1) : q > 0 ? uint32_t(q) : 0u;
    }
    uint32_t code(const Aabb& box) const {
        const glm::dvec3 c = centroid(box);
        return (spread_bits(cell(c.x, 0)) << 2) | (spread_bits(cell(c.y, 1)) << 1) |
               spread_bits(cell(c.z, 2));
    }
};

uint32_t digit(uint64_t key, int pass) {
    return uint32_t(key >> (kCodeShift + kDigitBits * pass)) & (kDigits - 1);
}

// Stable LSD radix sort of keys over fixed blocks: each block counts its digits, one serial scan
// turns the counts into each block's first slot per digit, each block scatters. A stable sort has
// one result, so the blocking and the thread count cannot show in it.
class RadixSort {
  public:
    RadixSort(BuildWorkspace& ws, size_t n) : n_(n), blocks_((n + kSortBlock - 1) / kSortBlock) {
        resize_on_huge_pages(ws.keys, n);
        resize_on_huge_pages(ws.key_swap, n);
        resize_on_huge_pages(ws.digit_counts, blocks_ * kDigits);
        a_ = ws.keys.data();
        b_ = ws.key_swap.data();
        counts_ = ws.digit_counts.data();
    }

    // Writes every primitive's key and counts the first digit in the same pass.
    void make_keys(std::span<const Aabb> boxes, const Quantizer& q) {
        for_blocks([&](size_t blk, size_t lo, size_t hi) {
            uint32_t* c = counts_ + blk * kDigits;
            std::fill(c, c + kDigits, 0u);
            for (size_t i = lo; i < hi; ++i) {
                const uint64_t key = (uint64_t(q.code(boxes[i])) << kCodeShift) | i;
                a_[i] = key;
                ++c[digit(key, 0)];
            }
        });
    }

    // Sorts; returns the sorted keys (one of the workspace's two buffers).
    const uint64_t* sort() {
        for (int pass = 0; pass < kPasses; ++pass) {
            if (pass > 0) count(pass);
            scan();
            scatter(pass);
            std::swap(a_, b_);
        }
        return a_;
    }

  private:
    template <class F>
    void for_blocks(F&& f) {
        tbb::parallel_for(tbb::blocked_range<size_t>(0, blocks_, 1),
                          [&](const tbb::blocked_range<size_t>& r) {
                              for (size_t blk = r.begin(); blk < r.end(); ++blk)
                                  f(blk, blk * kSortBlock, std::min(n_, (blk + 1) * kSortBlock));
                          });
    }

    void count(int pass) {
        for_blocks([&](size_t blk, size_t lo, size_t hi) {
            uint32_t* c = counts_ + blk * kDigits;
            std::fill(c, c + kDigits, 0u);
            for (size_t i = lo; i < hi; ++i) ++c[digit(a_[i], pass)];
        });
    }

    // Counts to first slots, digit by digit and block by block within a digit: that order makes
    // the scatter stable.
    void scan() {
        uint32_t sum = 0;
        for (uint32_t d = 0; d < kDigits; ++d)
            for (size_t blk = 0; blk < blocks_; ++blk) {
                uint32_t& c = counts_[blk * kDigits + d];
                const uint32_t here = c;
                c = sum;
                sum += here;
            }
    }

    void scatter(int pass) {
        for_blocks([&](size_t blk, size_t lo, size_t hi) {
            uint32_t* next = counts_ + blk * kDigits;
            for (size_t i = lo; i < hi; ++i) {
                const uint64_t key = a_[i];
                b_[next[digit(key, pass)]++] = key;
            }
        });
    }

    size_t n_, blocks_;
    uint64_t *a_ = nullptr, *b_ = nullptr;
    uint32_t* counts_ = nullptr;
};

// The hierarchy over sorted keys: a node over keys [begin, end) splits where the highest bit in
// which its first and last codes differ turns to 1; a run of equal codes splits at its middle.
// The first pass marks where leaves start; the prefix sums of the marks give every subtree's
// exact node count (2 leaves - 1), so the second pass writes each node straight to its final
// index with no shared counter.
class Hierarchy {
  public:
    Hierarchy(std::span<const Aabb> boxes, const uint64_t* keys, const BuildOptions& opt,
              BuildWorkspace& ws)
        : boxes_(boxes),
          keys_(keys),
          leaf_size_(uint32_t(opt.leaf_size)),
          n_(uint32_t(boxes.size())) {
        resize_on_huge_pages(ws.leaves_before, size_t(n_) + 1);
        leaves_before_ = ws.leaves_before.data();
    }

    void run(Bvh& out) {
        uint32_t* marks = leaves_before_;
        tbb::parallel_for(tbb::blocked_range<size_t>(0, size_t(n_) + 1, kSortBlock),
                          [&](const tbb::blocked_range<size_t>& r) {
                              std::fill(marks + r.begin(), marks + r.end(), 0u);
                          });
        mark(0, n_);
        const uint32_t leaves = prefix_sums();
        out.nodes.resize(2 * size_t(leaves) - 1);
        out.prims.resize(n_);
        nodes_ = out.nodes.data();
        prims_ = out.prims.data();
        emit(0, 1, 0, n_);
    }

  private:
    uint32_t code(uint32_t i) const { return uint32_t(keys_[i] >> kCodeShift); }

    uint32_t split(uint32_t begin, uint32_t end) const {
        const uint32_t first = code(begin), last = code(end - 1);
        if (first == last) return begin + (end - begin) / 2;
        const int low_bits = 31 - std::countl_zero(first ^ last);
        const uint64_t threshold = uint64_t((last >> low_bits) << low_bits) << kCodeShift;
        return uint32_t(std::lower_bound(keys_ + begin, keys_ + end, threshold) - keys_);
    }

    void mark(uint32_t begin, uint32_t end) {
        if (end - begin <= leaf_size_) {
            leaves_before_[begin] = 1;
            return;
        }
        const uint32_t mid = split(begin, end);
        if (end - begin >= kParallelGrain)
            tbb::parallel_invoke([&] { mark(begin, mid); }, [&] { mark(mid, end); });
        else {
            mark(begin, mid);
            mark(mid, end);
        }
    }

    // Marks to exclusive prefix sums, in place; returns the number of leaves.
    uint32_t prefix_sums() {
        uint32_t* v = leaves_before_;
        return tbb::parallel_scan(
            tbb::blocked_range<size_t>(0, size_t(n_) + 1, kSortBlock), uint32_t(0),
            [&](const tbb::blocked_range<size_t>& r, uint32_t sum, bool final) {
                for (size_t i = r.begin(); i < r.end(); ++i) {
                    const uint32_t mark = v[i];
                    if (final) v[i] = sum;
                    sum += mark;
                }
                return sum;
            },
            std::plus<uint32_t>());
    }

    // The node over [begin, end) goes to `index`, its descendants to [desc, desc + 2 leaves - 2).
    // Returns its box: a leaf's is the union of its primitives' boxes in leaf order, an interior
    // node's the union of its children's, as the validator forms them.
    Aabb emit(uint32_t index, uint32_t desc, uint32_t begin, uint32_t end) {
        Node& node = nodes_[index];
        Aabb box;
        if (end - begin <= leaf_size_) {
            for (uint32_t i = begin; i < end; ++i) {
                const uint32_t id = uint32_t(keys_[i]);
                prims_[i] = id;
                box.grow(boxes_[id]);
            }
            node.first = begin;
            node.count = end - begin;
            node.set_box(box);
            return box;
        }
        const uint32_t mid = split(begin, end);
        const uint32_t left_leaves = leaves_before_[mid] - leaves_before_[begin];
        Aabb right;
        if (end - begin >= kParallelGrain)
            tbb::parallel_invoke([&] { box = emit(desc, desc + 2, begin, mid); },
                                 [&] { right = emit(desc + 1, desc + 2 * left_leaves, mid, end); });
        else {
            box = emit(desc, desc + 2, begin, mid);
            right = emit(desc + 1, desc + 2 * left_leaves, mid, end);
        }
        box.grow(right);
        node.first = desc;
        node.count = 0;
        node.set_box(box);
        return box;
    }

    std::span<const Aabb> boxes_;
    const uint64_t* keys_;
    uint32_t leaf_size_, n_;
    uint32_t* leaves_before_ = nullptr;
    Node* nodes_ = nullptr;
    uint32_t* prims_ = nullptr;
};

}  // namespace

void build_lbvh(std::span<const Aabb> prim_boxes, const BuildOptions& options,
                BuildWorkspace& workspace, Bvh& out) {
    const Quantizer quantizer(centroid_bounds(prim_boxes));
    RadixSort sorter(workspace, prim_boxes.size());
    sorter.make_keys(prim_boxes, quantizer);
    const uint64_t* keys = sorter.sort();
    Hierarchy(prim_boxes, keys, options, workspace).run(out);
}

}  // namespace dr
