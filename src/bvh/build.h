#pragma once
// Top-down builders. They see primitive boxes and centroids only, never the tree's users, and
// return a Bvh whose node boxes are the exact unions of the primitive boxes. (rebuild_bvh in
// mesh_bvh.h hands them a mesh's triangle boxes one by one, as they are read.)
#include <span>
#include <string>
#include <type_traits>
#include <vector>

#include "bvh/bvh.h"

namespace dr {

enum class SplitStrategy {
    midpoint,  // the longest axis of the centroid bounds, cut at its middle
    sah,       // binned surface area heuristic: minimise a1*n1 + a2*n2 over the bin planes
    lbvh,      // linear: sorted by the Morton codes of the centroids, split where codes differ
};

struct BuildOptions {
    SplitStrategy strategy = SplitStrategy::sah;
    // Bins per axis for SAH; bins - 1 candidate planes per axis (10 bins = the seed's 9 planes).
    // More bins trace within noise and build slower (docs/performance.md).
    int sah_bins = 10;
    // A node with at most this many primitives becomes a leaf. The trace tree tests a leaf's
    // triangles eight or sixteen at a time, so big leaves trace faster (docs/performance.md);
    // fewer nodes also make builds and refits cheaper.
    int leaf_size = 16;
};

// Throws InputError for a bad option (names the option); never for bad geometry.
void check_build_options(const BuildOptions& options);
SplitStrategy parse_split_strategy(const std::string& name);  // "midpoint" | "sah" | "lbvh"
const char* to_string(SplitStrategy s);

// One primitive as the builder moves it around: its box, with its id in the padding, 32 bytes.
struct PrimRef {
    glm::vec3 min;
    uint32_t id;
    glm::vec3 max;
    uint32_t unused;
};

static_assert(std::is_trivially_default_constructible_v<PrimRef>, "lent memory needs no writes");

// The memory a build needs besides the tree, kept between builds: a tree rebuilt every frame
// reuses it rather than faulting in fresh pages each time. A workspace's first build gives it all
// back at its end, so that a tree built once keeps no dead memory beside itself and
// its trace tree; from its second build on, the workspace serves repeated rebuilds and keeps it.
struct BuildWorkspace {
    std::vector<PrimRef> refs;  // the primitives, partitioned in place node by node
    // The temporal builder's: 2n - 1 node slots (every subtree owns a fixed range of them), which
    // slots hold a node, slot -> index in the compacted tree, and its per-frame boxes.
    std::vector<Node> slots;
    std::vector<uint8_t> used;
    std::vector<uint32_t> remap;
    std::vector<Aabb> boxes;  // also the linear builder's copy of a mesh's triangle boxes
    // The linear builder's: (Morton code, id) keys and the radix sort's second buffer, its
    // per-block digit counts, and the number of leaves before each sorted position.
    std::vector<uint64_t> keys, key_swap;
    std::vector<uint32_t> digit_counts;
    std::vector<uint32_t> leaves_before;
    uint32_t builds = 0;  // builds of build_bvh and rebuild_bvh made with it
    // Memory lent for the next build's references by the owner of memory that is dead until the
    // build ends (lend_packet_memory in trace/mesh_trace_tree.h). A build whose references fit
    // uses it instead of `refs`, which it then frees, and ends the loan either way.
    std::span<PrimRef> lent;
};

// Builds over prim_boxes[i], i = 0..n-1; centroids are the box centres. Deterministic: the same
// boxes give the same tree for any thread count. Every node's descendants fill one contiguous
// range of the array, starting at its first child (what lets refit sweep subtrees in parallel).
Bvh build_bvh(std::span<const Aabb> prim_boxes, const BuildOptions& options = {});
// The same tree, built into `out` (whose storage is reused) with the workspace's memory.
void build_bvh(std::span<const Aabb> prim_boxes, const BuildOptions& options,
               BuildWorkspace& workspace, Bvh& out);

}  // namespace dr
