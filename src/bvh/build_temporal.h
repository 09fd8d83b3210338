#pragma once
// A tree built for the frames ahead (Bittner and Meister, T-SAH): a top-down binned SAH build
// whose planes minimise the SAH summed over sampled frames of the animation, so that the tree,
// refit through those frames, stays good on all of them rather than only on the frame it was
// built on. The tree keeps every builder's contract (docs/design.md): its node boxes are the
// exact unions of the build frame's primitive boxes.
#include <span>

#include "bvh/build.h"

namespace dr {

// At most this many sampled frames, the build frame included.
constexpr size_t kMaxTemporalSamples = 16;

// Which point of a primitive its bin is chosen by.
enum class TemporalBinning {
    build_frame,  // its centroid on the build frame
    mean,         // the mean of its centroids over the samples
};

struct TemporalOptions {
    TemporalBinning binning = TemporalBinning::mean;
    // Each sample's areas divided by its root box's, so that a mesh that grows through the
    // window does not weigh its late frames more.
    bool normalise = true;
};

// frames[s][i]: primitive i's box at sample s; frames[0] is the build frame, whose unions give
// the node boxes. Every sample has the same primitive count. A plane's cost is the sum over
// samples of (A_left,s * n_left + A_right,s * n_right), weighted as `temporal` says.
// `options.strategy` is ignored (always binned); bins and leaf size apply as for build_bvh. The
// workspace's `boxes` hold copies of the samples in build order, so no sample may live there.
// Deterministic for any thread count. Throws InputError for bad options, no samples, too many
// samples or samples of unequal sizes.
void build_temporal_bvh(std::span<const std::span<const Aabb>> frames, const BuildOptions& options,
                        BuildWorkspace& workspace, Bvh& out, const TemporalOptions& temporal = {});

// The SAH cost (TreeMetrics::sah_cost) of `bvh`'s shape with its boxes recomputed from
// `prim_boxes`, without touching the tree: what the tree would cost refit to that frame.
double sah_cost_refit_to(const Bvh& bvh, std::span<const Aabb> prim_boxes);

}  // namespace dr
