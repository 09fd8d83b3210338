#include "bvh/build.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstring>
#include <limits>
#include <memory>

#ifdef __GLIBC__
#include <malloc.h>
#endif

#include "base/huge_pages.h"
#include "bvh/build_lbvh.h"
#include "bvh/mesh_bvh.h"

namespace dr {

namespace {

// Below this many primitives a subtree is built on one thread; above, the two children of a node
// are built in parallel and per-node passes are split over threads.
constexpr uint32_t kParallelGrain = 16384;
constexpr int kMaxBins = 256;
// Past this depth nodes split at the object median, which halves the count each level; so no tree
// is deeper than 64 + 32 levels and traversal's fixed stack (kTraversalStack) always suffices.
constexpr int kHeuristicDepth = 64;

// Four floats in one register through the GCC/Clang vector extension (SSE on x86-64, NEON on
// arm64): the builder's work per primitive is min, max and a few multiplies on whole boxes.
// Lane 3 is kept at zero. vmin and vmax pick as glm::min and glm::max do, so that boxes are the
// same bits as the scalar unions of the validator and of refit.
using F4 = float __attribute__((vector_size(16)));
using I4 = int32_t __attribute__((vector_size(16)));

constexpr float kInf = std::numeric_limits<float>::infinity();

F4 vmin(F4 a, F4 b) {
    return b < a ? b : a;
}
F4 vmax(F4 a, F4 b) {
    return a < b ? b : a;
}
F4 splat(float x) {
    return F4{x, x, x, 0.f};
}
F4 to_f4(const glm::vec3& v) {
    return F4{v.x, v.y, v.z, 0.f};
}
glm::vec3 to_vec3(F4 v) {
    return {v[0], v[1], v[2]};
}

// A reference's box as two registers: 16 bytes from min (id masked out), 16 from max.
struct Box4 {
    F4 lo, hi;
    explicit Box4(const PrimRef& r) {
        static_assert(sizeof(PrimRef) == 32 && offsetof(PrimRef, max) == 16);
        std::memcpy(&lo, &r, 16);
        std::memcpy(&hi, reinterpret_cast<const char*>(&r) + 16, 16);
        const I4 xyz{-1, -1, -1, 0};
        lo = F4(I4(lo) & xyz);
        hi = F4(I4(hi) & xyz);
    }
    // The same expression as Aabb::center(), so that a centroid is the same float wherever
    // computed.
    F4 centroid() const { return 0.5f * (lo + hi); }
};

struct Bounds4 {
    F4 lo = splat(kInf), hi = splat(-kInf);
    void grow(F4 l, F4 h) {
        lo = vmin(lo, l);
        hi = vmax(hi, h);
    }
    Aabb aabb() const { return {to_vec3(lo), to_vec3(hi)}; }
};

struct RangeBounds {
    Bounds4 box;       // union of the primitive boxes
    Bounds4 centroid;  // bounds of the centroids: what chooses the split planes
    void grow(const Box4& b, F4 c) {
        box.grow(b.lo, b.hi);
        centroid.grow(c, c);
    }
    void grow(const RangeBounds& o) {
        box.grow(o.box.lo, o.box.hi);
        centroid.grow(o.centroid.lo, o.centroid.hi);
    }
};

// Maps a centroid to its bin on each axis. An axis without extent cannot be split and gets scale
// 0 (everything in bin 0). The floats are clamped before conversion, so huge or NaN products (a
// subnormal extent makes the scale infinite; an extent past the float range makes it 0 and
// inf * 0 NaN) still give bins in range: NaN goes to bin 0, since vmax keeps its first operand
// when the comparison is false. Only this clamp guards the conversion: UBSan does not check
// __builtin_convertvector (measured: an inf lane converts silently to INT_MIN under
// -fsanitize=undefined), and an out-of-range bin indexes far outside Bins.
struct BinMap {
    F4 lo, scale, last;
    BinMap(const Aabb& centroid_box, int bins)
        : lo(to_f4(centroid_box.min)), scale(splat(0.f)), last(splat(float(bins - 1))) {
        const glm::vec3 e = centroid_box.extent();
        for (int a = 0; a < 3; ++a) scale[a] = e[a] > 0.f ? float(bins) / e[a] : 0.f;
    }
    I4 bins(F4 c) const {
        return __builtin_convertvector(vmin(vmax(splat(0.f), (c - lo) * scale), last), I4);
    }
};

// Per-axis bins: boxes and primitive counts. Only the first `size` bins of each axis are used,
// and only those are cleared and merged.
struct Bins {
    int size = 0;
    F4 lo[3][kMaxBins], hi[3][kMaxBins];
    uint32_t count[3][kMaxBins];

    void clear(int bins) {
        size = bins;
        for (int a = 0; a < 3; ++a)
            for (int k = 0; k < bins; ++k) {
                lo[a][k] = splat(kInf);
                hi[a][k] = splat(-kInf);
                count[a][k] = 0;
            }
    }
    // One pass over the primitives bins all three axes.
    void add(const PrimRef* r, const PrimRef* end, const BinMap& map) {
        for (; r != end; ++r) {
            const Box4 b(*r);
            const I4 k = map.bins(b.centroid());
            for (int a = 0; a < 3; ++a) {
                lo[a][k[a]] = vmin(lo[a][k[a]], b.lo);
                hi[a][k[a]] = vmax(hi[a][k[a]], b.hi);
                ++count[a][k[a]];
            }
        }
    }
    void merge(const Bins& o) {
        for (int a = 0; a < 3; ++a)
            for (int k = 0; k < size; ++k) {
                lo[a][k] = vmin(lo[a][k], o.lo[a][k]);
                hi[a][k] = vmax(hi[a][k], o.hi[a][k]);
                count[a][k] += o.count[a][k];
            }
    }
};

struct Split {
    int axis = -1;
    int bin = 0;  // primitives in bins 0..bin go left
    float cost = std::numeric_limits<float>::infinity();
};

// Aabb::area() of a non-empty box, the same expression.
float area(const Bounds4& b) {
    const F4 e = b.hi - b.lo;
    return 2.f * (e[0] * e[1] + e[1] * e[2] + e[2] * e[0]);
}

// The plane minimising a1*n1 + a2*n2 over the axes that have extent.
Split best_split(const Bins& bins, const Aabb& centroid_box) {
    const int nb = bins.size;
    Split best;
    std::array<float, kMaxBins> right_cost;
    for (int axis = 0; axis < 3; ++axis) {
        if (centroid_box.extent()[axis] <= 0.f) continue;
        const uint32_t* counts = bins.count[axis];
        // An empty bin changes neither box nor count, so it reuses the cost before it.
        Bounds4 acc;
        uint32_t count = 0;
        float cost = -1.f;                  // nothing on this side yet
        for (int k = nb - 1; k > 0; --k) {  // right side of plane k: bins k..nb-1
            if (counts[k]) {
                acc.grow(bins.lo[axis][k], bins.hi[axis][k]);
                count += counts[k];
                cost = area(acc) * float(count);
            }
            right_cost[k] = cost;
        }
        acc = Bounds4{};
        count = 0;
        for (int k = 0; k < nb - 1; ++k) {  // left side: bins 0..k
            if (counts[k]) {
                acc.grow(bins.lo[axis][k], bins.hi[axis][k]);
                count += counts[k];
                cost = area(acc) * float(count);
            }
            if (count == 0 || right_cost[k + 1] < 0.f) continue;
            const float total = cost + right_cost[k + 1];
            if (total < best.cost) best = {axis, k, total};
        }
    }
    return best;
}

// An interior node's children index moved by `shift` (a leaf's `first` indexes prims: it stays).
Node shifted(Node node, size_t shift) {
    if (!node.is_leaf()) node.first += uint32_t(shift);
    return node;
}

class Builder {
  public:
    // Over n primitives, box_of(i) giving primitive i's box: the references are filled straight
    // from it, so that no array of boxes need exist beside them.
    template <class BoxOf>
    Builder(uint32_t n, BoxOf&& box_of, const BuildOptions& opt, BuildWorkspace& ws)
        : opt_(opt), ws_(ws), n_(n) {
        if (ws.lent.size() >= n) {
            refs_ = ws.lent.data();
            ws.refs = {};
        } else {
            resize_on_huge_pages(ws.refs, n);
            refs_ = ws.refs.data();
        }
        root_ = tbb::parallel_reduce(
            tbb::blocked_range<uint32_t>(0, n, kParallelGrain / 4), RangeBounds{},
            [&](const tbb::blocked_range<uint32_t>& r, RangeBounds acc) {
                for (uint32_t i = r.begin(); i < r.end(); ++i) {
                    const Aabb box = box_of(i);
                    refs_[i] = {box.min, i, box.max, 0};
                    const Box4 b(refs_[i]);
                    acc.grow(b, b.centroid());
                }
                return acc;
            },
            [](RangeBounds a, const RangeBounds& b) {
                a.grow(b);
                return a;
            });
    }

    // The nodes go into out.nodes in the order that a layout with a fixed range per subtree
    // squeezed of its gaps would give: each node's children as a pair, then the first child's
    // descendants, then the second's. That order depends only on the splits, never on which
    // thread built what.
    void run(Bvh& out) {
        const std::unique_ptr<Subtree> top = build_large(0, n_, 0, root_);
        resize_on_huge_pages(out.nodes, 1 + top->size);  // reused storage when it is big enough
        place(*top, out.nodes.data(), 0, 1);
        out.prims.resize(n_);
        uint32_t* prims = out.prims.data();
        tbb::parallel_for(tbb::blocked_range<size_t>(0, n_, 1 << 14),
                          [&](const tbb::blocked_range<size_t>& r) {
                              for (size_t i = r.begin(); i < r.end(); ++i) prims[i] = refs_[i].id;
                          });
    }

  private:
    RangeBounds bounds_of(uint32_t begin, uint32_t end) const {
        auto serial = [&](uint32_t b, uint32_t e) {
            RangeBounds r;
            for (uint32_t i = b; i < e; ++i) {
                const Box4 box(refs_[i]);
                r.grow(box, box.centroid());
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

    // A subtree as built: its root, and the root's descendants either in one vector with child
    // indices local to it (a subtree small enough to be built on one thread), or as the subtrees
    // of its two children (a large node's, built in parallel). They are laid out once every
    // size is known, each node copied once.
    struct Subtree {
        Node root;
        std::vector<Node> desc;
        std::unique_ptr<Subtree> kids[2];
        size_t size = 0;  // the root's descendants
    };

    std::unique_ptr<Subtree> build_large(uint32_t begin, uint32_t end, int depth,
                                         const RangeBounds& rb) {
        auto sub = std::make_unique<Subtree>();
        const uint32_t n = end - begin;
        if (n < kParallelGrain) {
            // Room for the nodes such a subtree usually has; it grows if it has more.
            sub->desc.reserve(std::min<size_t>(2 * size_t(n), 4 * size_t(n) / opt_.leaf_size + 64));
            sub->root = build(sub->desc, begin, end, depth, rb, nullptr);
            sub->size = sub->desc.size();
            return sub;
        }
        // More primitives than a leaf holds: an interior node.
        RangeBounds left, right;
        const uint32_t mid = partition(begin, end, depth, rb.centroid.aabb(), nullptr, left, right);
        sub->root.set_box(rb.box.aabb());
        sub->root.first = 0;
        sub->root.count = 0;
        tbb::parallel_invoke([&] { sub->kids[0] = build_large(begin, mid, depth + 1, left); },
                             [&] { sub->kids[1] = build_large(mid, end, depth + 1, right); });
        sub->size = 2 + sub->kids[0]->size + sub->kids[1]->size;
        return sub;
    }

    // Writes sub's root to nodes[at] and its descendants from nodes[desc] on.
    static void place(const Subtree& sub, Node* nodes, size_t at, size_t desc) {
        if (!sub.kids[0]) {
            nodes[at] = shifted(sub.root, desc);
            for (size_t i = 0; i < sub.desc.size(); ++i)
                nodes[desc + i] = shifted(sub.desc[i], desc);
            return;
        }
        Node root = sub.root;
        root.first = uint32_t(desc);
        nodes[at] = root;
        tbb::parallel_invoke(
            [&] { place(*sub.kids[0], nodes, desc, desc + 2); },
            [&] { place(*sub.kids[1], nodes, desc + 1, desc + 2 + sub.kids[0]->size); });
    }

    // The subtree over refs [begin, end), fewer than kParallelGrain, on this thread: returns its
    // root and appends the root's descendants to `out` (child indices are positions in `out`),
    // each node's children as a pair, then the first child's descendants, then the second's.
    // `rb` is the range's bounds, found by the parent's partition. `scratch` holds the subtree's
    // bins (null at its root).
    Node build(std::vector<Node>& out, uint32_t begin, uint32_t end, int depth,
               const RangeBounds& rb, Bins* scratch) {
        const uint32_t n = end - begin;
        Node node;
        node.set_box(rb.box.aabb());
        if (n <= uint32_t(opt_.leaf_size)) {
            node.first = begin;
            node.count = n;
            return node;
        }
        std::unique_ptr<Bins> own;
        if (!scratch && opt_.strategy == SplitStrategy::sah) {
            own = std::make_unique<Bins>();
            scratch = own.get();
        }
        RangeBounds left, right;
        const uint32_t mid = partition(begin, end, depth, rb.centroid.aabb(), scratch, left, right);
        const size_t kids = out.size();
        out.resize(kids + 2);  // std::vector grows geometrically
        node.first = uint32_t(kids);
        node.count = 0;
        const Node first = build(out, begin, mid, depth + 1, left, scratch);
        out[kids] = first;
        const Node second = build(out, mid, end, depth + 1, right, scratch);
        out[kids + 1] = second;
        return node;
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
                                   [&](F4 centroid) { return centroid[axis] < plane; });
            } else {
                const BinMap map(centroid_box, opt_.sah_bins);
                const Split s = sah_split(begin, end, map, centroid_box, scratch);
                if (s.axis >= 0)
                    cut = partition_by(begin, end, left, right, [&](F4 centroid) {
                        return map.bins(centroid)[s.axis] <= s.bin;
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

    // In-place partition by goes_left(centroid) that also gathers each side's bounds, so that
    // children need no pass of their own to find them.
    template <class GoesLeft>
    uint32_t partition_by(uint32_t begin, uint32_t end, RangeBounds& left_out,
                          RangeBounds& right_out, GoesLeft&& goes_left) {
        PrimRef* l = refs_ + begin;
        PrimRef* r = refs_ + end;
        RangeBounds left, right;  // locals, so that they stay in registers while refs move
        auto take = [&](RangeBounds& side, const PrimRef& ref) {
            const Box4 b(ref);
            side.grow(b, b.centroid());
        };
        for (;;) {
            for (; l < r; ++l) {
                const Box4 b(*l);
                const F4 c = b.centroid();
                if (!goes_left(c)) break;
                left.grow(b, c);
            }
            for (; l < r; --r) {
                const Box4 b(r[-1]);
                const F4 c = b.centroid();
                if (goes_left(c)) break;
                right.grow(b, c);
            }
            if (l == r) break;
            std::swap(*l, r[-1]);
            take(left, *l++);
            take(right, *--r);
        }
        left_out = left;
        right_out = right;
        return uint32_t(l - refs_);
    }

    // The object median along `axis`, ties broken by primitive id, so that even identical
    // centroids split and the build terminates.
    uint32_t median_split(uint32_t begin, uint32_t end, int axis) {
        const uint32_t mid = begin + (end - begin) / 2;
        std::nth_element(refs_ + begin, refs_ + mid, refs_ + end,
                         [&](const PrimRef& a, const PrimRef& b) {
                             const float ca = Box4(a).centroid()[axis];
                             const float cb = Box4(b).centroid()[axis];
                             return ca < cb || (ca == cb && a.id < b.id);
                         });
        return mid;
    }

    BuildOptions opt_;
    BuildWorkspace& ws_;
    uint32_t n_;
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
    if (name == "lbvh") return SplitStrategy::lbvh;
    throw InputError("builder '" + name + "': expected midpoint, sah or lbvh");
}

const char* to_string(SplitStrategy s) {
    switch (s) {
        case SplitStrategy::midpoint:
            return "midpoint";
        case SplitStrategy::sah:
            return "sah";
        case SplitStrategy::lbvh:
            return "lbvh";
    }
    return "?";
}

namespace {

void build_with(std::span<const Aabb> prim_boxes, const BuildOptions& options,
                BuildWorkspace& workspace, Bvh& out) {
    check_build_options(options);
    if (prim_boxes.empty()) {
        out.nodes.clear();
        out.prims.clear();
        return;
    }
    if (options.strategy == SplitStrategy::lbvh)
        build_lbvh(prim_boxes, options, workspace, out);
    else
        Builder(
            uint32_t(prim_boxes.size()), [&](uint32_t i) { return prim_boxes[i]; }, options,
            workspace)
            .run(out);
}

template <class T>
size_t capacity_bytes(const std::vector<T>& v) {
    return v.capacity() * sizeof(T);
}

size_t bytes_held(const BuildWorkspace& w) {
    return capacity_bytes(w.refs) + capacity_bytes(w.slots) + capacity_bytes(w.used) +
           capacity_bytes(w.remap) + capacity_bytes(w.boxes) + capacity_bytes(w.keys) +
           capacity_bytes(w.key_swap) + capacity_bytes(w.digit_counts) +
           capacity_bytes(w.leaves_before);
}

// Below this, memory given back is not worth a walk of the allocator's heap.
constexpr size_t kTrimBytes = size_t(8) << 20;

// Counts a build made with `ws` and, if it was the first, frees the workspace's memory.
void after_build(BuildWorkspace& ws) {
    ws.lent = {};
    if (++ws.builds > 1) return;
    const size_t held = bytes_held(ws);
    ws = BuildWorkspace{};
    ws.builds = 1;
#ifdef __GLIBC__
    // What the heap freed would otherwise stay resident, unused, beside the trace tree made next.
    if (held >= kTrimBytes) malloc_trim(0);
#else
    (void)held;
#endif
}

}  // namespace

void build_bvh(std::span<const Aabb> prim_boxes, const BuildOptions& options,
               BuildWorkspace& workspace, Bvh& out) {
    build_with(prim_boxes, options, workspace, out);
    if (!prim_boxes.empty()) after_build(workspace);
    workspace.lent = {};
}

// Declared in mesh_bvh.h; here, because it builds with the builder's own primitive source.
void rebuild_bvh(Bvh& out, const TriangleMesh& mesh, const BuildOptions& options,
                 BuildWorkspace& workspace) {
    check_build_options(options);
    if (mesh.triangle_count() == 0) {
        out.nodes.clear();
        out.prims.clear();
        workspace.lent = {};
        return;
    }
    if (options.strategy == SplitStrategy::lbvh) {
        // The linear builder reads a box array; it lives in the workspace like the rest.
        fill_triangle_boxes(mesh, workspace.boxes);
        build_lbvh(workspace.boxes, options, workspace, out);
    } else {
        Builder(
            uint32_t(mesh.triangle_count()), [&](uint32_t i) { return mesh.triangle_bounds(i); },
            options, workspace)
            .run(out);
    }
    after_build(workspace);
}

// Its workspace dies here: nothing to give back early.
Bvh build_bvh(std::span<const Aabb> prim_boxes, const BuildOptions& options) {
    BuildWorkspace workspace;
    Bvh bvh;
    build_with(prim_boxes, options, workspace, bvh);
    return bvh;
}

}  // namespace dr
