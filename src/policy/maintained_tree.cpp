#include "policy/maintained_tree.h"

#include <algorithm>

#include "base/stopwatch.h"
#include "bvh/build_temporal.h"
#include "bvh/mesh_bvh.h"
#include "bvh/refit.h"

namespace dr {

namespace {

// A tree whose boxes are exactly as built cannot have degraded, whatever the frame's work did.
// (The SAH cost alone would not do: it is relative to the root box, so a mesh flying apart
// evenly keeps it while its traversal work grows.)
bool changed_since_build(const TreeMetrics& now, const TreeMetrics& at_build) {
    return now.total_volume != at_build.total_volume || now.total_area != at_build.total_area ||
           now.sah_cost != at_build.sah_cost;
}

}  // namespace

std::vector<int64_t> window_samples(int64_t start, int64_t end, uint32_t samples) {
    std::vector<int64_t> out;
    const int64_t span = end - start;
    const int64_t n = std::min<int64_t>(std::max<uint32_t>(samples, 1), span + 1);
    for (int64_t j = 0; j < n; ++j)
        out.push_back(n == 1 ? start : start + (j * span + (n - 1) / 2) / (n - 1));
    return out;
}

// Metrics are taken after the refit because volume:G and sah:G judge the refit tree.
template <class Refit, class Rebuild>
TreeStep MaintainedTree::step(int64_t frame, const RebuildPolicy& policy, bool force,
                              Refit&& refit_tree, Rebuild&& rebuild_tree) {
    TreeStep step;
    Stopwatch clock;
    auto build = [&] {
        rebuild_tree();
        // A temporal tree may have been built on its window's first frame and refit to this one.
        step.metrics = built_frame_ == frame ? metrics_at_build_ : compute_metrics(bvh_);
        step.built = true;
    };
    const bool window_over = window_end_ >= 0 && frame > window_end_;
    if (force || !built() || frame < built_frame_ || window_over ||
        policy.rebuild_before_refit(history(frame))) {
        build();
    } else {
        refit_tree();
        if (policy.measures_tree()) {
            step.metrics = compute_metrics(bvh_);
            if (policy.rebuild_after_refit(history(frame, step.metrics))) build();
        }
    }
    step.ms = clock.ms();
    // Outside the timed part: only volume:G and sah:G need the refit tree's metrics to decide,
    // but the caller always needs them.
    if (!step.built && !policy.measures_tree()) step.metrics = compute_metrics(bvh_);
    cost_.degraded = changed_since_build(step.metrics, metrics_at_build_);
    return step;
}

TreeStep MaintainedTree::update(int64_t frame, const RebuildPolicy& policy, bool force,
                                const TriangleMesh& mesh, const BuildOptions& build,
                                BuildWorkspace& workspace, const FutureBoxes* future) {
    const uint32_t k = future ? policy.temporal_window() : 0;
    return step(
        frame, policy, force, [&] { refit(mesh); },
        [&] {
            if (k)
                rebuild_temporal(frame, k, *future, mesh, build, workspace);
            else
                rebuild(frame, mesh, build, workspace);
        });
}

TreeStep MaintainedTree::update(int64_t frame, const RebuildPolicy& policy,
                                std::span<const Aabb> boxes, const BuildOptions& build) {
    return step(
        frame, policy, false, [&] { refit(boxes); }, [&] { rebuild(frame, boxes, build); });
}

void MaintainedTree::after_build(int64_t frame, double build_ms) {
    cost_.on_build(build_ms);
    metrics_at_build_ = compute_metrics(bvh_);
    built_frame_ = frame;
}

void MaintainedTree::rebuild(int64_t frame, const TriangleMesh& mesh, const BuildOptions& build,
                             BuildWorkspace& workspace) {
    window_end_ = -1;
    Stopwatch clock;
    rebuild_bvh(bvh_, mesh, build, workspace);
    remake_trace_tree(trace_, bvh_, mesh);
    after_build(frame, clock.ms());
}

void MaintainedTree::rebuild(int64_t frame, std::span<const Aabb> boxes,
                             const BuildOptions& build) {
    window_end_ = -1;
    Stopwatch clock;
    bvh_ = build_bvh(boxes, build);
    after_build(frame, clock.ms());
}

void MaintainedTree::rebuild_temporal(int64_t frame, uint32_t k, const FutureBoxes& future,
                                      const TriangleMesh& mesh, const BuildOptions& build,
                                      BuildWorkspace& workspace) {
    Stopwatch clock;
    const int64_t window = future.first_frame + (frame - future.first_frame) / k * k;
    const int64_t end = std::min(window + k - 1, std::max(future.last_frame, frame));
    const uint32_t samples = std::min(k, kTemporalSamples);
    std::span<const std::span<const Aabb>> boxes;
    int64_t start = built() ? frame : window;
    if (start != frame) boxes = future.boxes(window_samples(start, end, samples));
    if (boxes.empty()) {
        start = frame;
        boxes = future.boxes(window_samples(start, end, samples));
    }
    if (boxes.empty()) return rebuild(frame, mesh, build, workspace);
    build_temporal_bvh(boxes, build, workspace, bvh_);
    remake_trace_tree(trace_, bvh_, mesh);
    after_build(start, clock.ms());
    if (start != frame) refit(mesh);
    window_end_ = end;
}

void MaintainedTree::refit(const TriangleMesh& mesh) {
    refit_mesh_tree(bvh_, trace_, mesh);
}

void MaintainedTree::refit(std::span<const Aabb> boxes) {
    refit_with_leaf_bounds(bvh_, [&](std::span<const uint32_t> ids, size_t) {
        Aabb box;
        for (uint32_t i : ids) box.grow(boxes[i]);
        return box;
    });
}

TreeHistory MaintainedTree::history(int64_t frame) const {
    TreeHistory h;
    h.frames_since_build = uint32_t(frame - built_frame_);
    h.cost = cost_;
    return h;
}

// A flat mesh (a sheet) has no volume; its boxes' summed area measures it instead.
TreeHistory MaintainedTree::history(int64_t frame, const TreeMetrics& now) const {
    TreeHistory h = history(frame);
    const TreeMetrics& b = metrics_at_build_;
    h.volume_ratio = b.total_volume > 0 ? now.total_volume / b.total_volume
                     : b.total_area > 0 ? now.total_area / b.total_area
                                        : 1;
    h.sah_ratio = b.sah_cost > 0 ? now.sah_cost / b.sah_cost : 1;
    return h;
}

}  // namespace dr
