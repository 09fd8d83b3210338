#include "trace/wide_bvh.h"

#include <sys/mman.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_for_each.h>

#include <algorithm>
#include <cassert>
#include <cstdint>
#include <limits>
#include <new>
#include <utility>

#include "base/huge_pages.h"

namespace dr {

namespace {

// n elements on pages mapped for them alone and unmapped on destruction, zeroed as every fresh
// anonymous mapping is. The collapse's scratch is freed just before the trace tree's big buffers
// are filled: from the heap, its pages would stay resident, freed but unused, all that time. A
// large one is mapped whole 2 MB pages, aligned, so that it faults in a few huge pages rather
// than hundreds of small ones on every rebuild.
template <class T>
class ScratchPages {
  public:
    explicit ScratchPages(size_t n) {
        constexpr size_t kHuge = size_t(2) << 20;
        bytes_ = std::max<size_t>(n * sizeof(T), 1);
        if (bytes_ < kHuge) {
            data_ = static_cast<T*>(map(bytes_));
            return;
        }
        bytes_ = (bytes_ + kHuge - 1) & ~(kHuge - 1);
        char* const raw = static_cast<char*>(map(bytes_ + kHuge));
        const uintptr_t at = (reinterpret_cast<uintptr_t>(raw) + kHuge - 1) & ~(kHuge - 1);
        char* const aligned = reinterpret_cast<char*>(at);
        if (aligned > raw) munmap(raw, size_t(aligned - raw));
        if (aligned + bytes_ < raw + bytes_ + kHuge)
            munmap(aligned + bytes_, size_t(raw + bytes_ + kHuge - (aligned + bytes_)));
        madvise(aligned, bytes_, MADV_HUGEPAGE);
        data_ = reinterpret_cast<T*>(aligned);
    }
    ~ScratchPages() { munmap(data_, bytes_); }
    ScratchPages(const ScratchPages&) = delete;
    ScratchPages& operator=(const ScratchPages&) = delete;

    T* data() const { return data_; }
    T& operator[](size_t i) const { return data_[i]; }

  private:
    static void* map(size_t bytes) {
        void* p = mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
        if (p == MAP_FAILED) throw std::bad_alloc();
        return p;
    }

    size_t bytes_ = 0;
    T* data_ = nullptr;
};

// Which binary nodes become wide nodes is chosen to minimise the summed surface area of the wide
// nodes, the expected number of wide nodes a ray visits (every leaf is a slot of some node
// either way, so the leaves' costs do not depend on the choice). Per binary node n and number of
// slots k, cost(n, k) is the least such sum for n's subtree standing in a wide node as at most k
// slots: one slot (a leaf costs nothing more, an interior node costs its own wide node), or n
// opened into its children's slots. A bottom-up sweep fills the table; opening a wide node then
// follows the table's choices.
class SlotCosts {
  public:
    // Fills the table for `bvh` into `table` (kWidth floats per binary node).
    SlotCosts(const Bvh& bvh, float* table) : bvh_(bvh), cost_(table) {
        for (size_t n = bvh.nodes.size(); n-- > 0;) fill(uint32_t(n));
    }

    // The slots of the wide node of binary node b: its subtree's frontier in at most kWidth.
    int open(uint32_t b, uint32_t slots[kWidth]) const {
        int n = 0;
        int first_slots = 1;
        if (bvh_.nodes[b].is_leaf()) {
            slots[n++] = b;
        } else {
            children_cost(b, kWidth, first_slots);
            emit_children(b, kWidth, first_slots, slots, n);
        }
        return n;
    }

  private:
    const float* row(uint32_t n) const { return &cost_[size_t(n) * kWidth]; }

    // The best cost of n's two children in k slots (2 <= k), and the first child's share of them.
    float children_cost(uint32_t n, int k, int& first_slots) const {
        const uint32_t c = bvh_.nodes[n].first;
        const float *a = row(c), *b = row(c + 1);
        float best = std::numeric_limits<float>::infinity();
        for (int k1 = 1; k1 < k; ++k1) {
            const float sum = a[k1 - 1] + b[k - k1 - 1];
            if (sum < best) {
                best = sum;
                first_slots = k1;
            }
        }
        return best;
    }

    void fill(uint32_t n) {
        float* out = &cost_[size_t(n) * kWidth];
        if (bvh_.nodes[n].is_leaf()) return std::fill(out, out + kWidth, 0.f);
        int unused = 1;
        float split[kWidth + 1];  // split[k]: the children's best in k slots
        for (int k = 2; k <= kWidth; ++k) split[k] = children_cost(n, k, unused);
        const float own = bvh_.nodes[n].box().area() + split[kWidth];
        out[0] = own;
        for (int k = 2; k <= kWidth; ++k) out[k - 1] = std::min(own, split[k]);
    }

    // Appends the frontier of n's subtree in at most k slots. Opening wins ties: the same visits
    // in fewer wide nodes.
    void emit(uint32_t n, int k, uint32_t slots[kWidth], int& count) const {
        int first_slots = 1;
        if (k >= 2 && !bvh_.nodes[n].is_leaf() && children_cost(n, k, first_slots) <= row(n)[0])
            emit_children(n, k, first_slots, slots, count);
        else
            slots[count++] = n;
    }
    // The children's frontiers, the first in first_slots of the k.
    void emit_children(uint32_t n, int k, int first_slots, uint32_t slots[kWidth],
                       int& count) const {
        const uint32_t c = bvh_.nodes[n].first;
        emit(c, first_slots, slots, count);
        emit(c + 1, k - first_slots, slots, count);
    }

    const Bvh& bvh_;
    float* cost_;
};

// Below this depth of the wide tree the marking hands subtrees to other threads; beyond it each
// thread walks its subtree alone (4^6 tasks at most, plenty for a few cores).
constexpr int kTaskDepth = 6;

// Sets marks[b] = 1 for every binary node that a wide node takes. Which nodes those are depends
// only on the tree, so the marks come out the same in any order of work.
void mark_wide_roots(const Bvh& bvh, const SlotCosts& costs, uint32_t* marks) {
    struct Pending {
        uint32_t node;
        int depth;
    };
    auto mark_subtree = [&](uint32_t root) {
        uint32_t stack[kWideStack];
        int top = 0;
        stack[top++] = root;
        while (top > 0) {
            const uint32_t b = stack[--top];
            marks[b] = 1;
            uint32_t slots[kWidth];
            const int n = costs.open(b, slots);
            for (int k = 0; k < n; ++k)
                if (!bvh.nodes[slots[k]].is_leaf()) stack[top++] = slots[k];
        }
    };
    const Pending root{0, 0};
    tbb::parallel_for_each(&root, &root + 1, [&](Pending p, tbb::feeder<Pending>& feeder) {
        if (p.depth >= kTaskDepth) return mark_subtree(p.node);
        marks[p.node] = 1;
        uint32_t slots[kWidth];
        const int n = costs.open(p.node, slots);
        for (int k = 0; k < n; ++k)
            if (!bvh.nodes[slots[k]].is_leaf()) feeder.add({slots[k], p.depth + 1});
    });
}

// The wide node of binary node `b` (a marked one); `rank` numbers the marked nodes.
WideNode wide_node_of(const Bvh& bvh, const SlotCosts& costs, uint32_t b, const uint32_t* rank,
                      WideBvh& wide) {
    uint32_t slots[kWidth];
    const int n = costs.open(b, slots);
    WideNode node{};
    const uint32_t w = rank[b];
    for (int k = 0; k < kWidth; ++k) {
        if (k >= n) {
            set_slot_box(node, k, Aabb{});
            continue;
        }
        const Node& child = bvh.nodes[slots[k]];
        set_slot_box(node, k, child.box());
        node.first[k] = child.is_leaf() ? child.first : rank[slots[k]];
        node.count[k] = child.count;
        wide.slot_of[slots[k]] = w * kWidth + uint32_t(k);
    }
    return node;
}

}  // namespace

WideBvh collapse(const Bvh& bvh) {
    WideBvh wide;
    collapse_into(bvh, wide);
    return wide;
}

void collapse_into(const Bvh& bvh, WideBvh& wide) {
    if (bvh.empty()) {
        wide.nodes.clear();
        wide.slot_of.clear();
        return;
    }
    const size_t n = bvh.nodes.size();
    wide.root_box = bvh.nodes[0].box();
    // Mark, number the marks in binary order (an exclusive scan: rank[n] is the count), fill.
    // The table and the ranks live only here: kept in the tree, they would sit beside it for
    // its whole life, and beside the next build's workspace.
    const ScratchPages<uint32_t> rank(n + 1);  // zeroed: no node marked yet
    resize_on_huge_pages(wide.slot_of, n);
    std::fill(wide.slot_of.begin(), wide.slot_of.end(), kNoSource);
    const ScratchPages<float> cost_table(n * kWidth);
    const SlotCosts costs(bvh, cost_table.data());
    mark_wide_roots(bvh, costs, rank.data());
    uint32_t count = 0;
    for (size_t b = 0; b <= n; ++b) count += std::exchange(rank[b], count);
    resize_on_huge_pages(wide.nodes, count);
    tbb::parallel_for(
        tbb::blocked_range<size_t>(0, n, 4096), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t b = r.begin(); b < r.end(); ++b)
                if (rank[b + 1] != rank[b])
                    wide.nodes[rank[b]] = wide_node_of(bvh, costs, uint32_t(b), rank.data(), wide);
        });
}

}  // namespace dr
