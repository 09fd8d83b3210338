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

// The render time a repair saves per frame: the tree's share of the frame, in proportion to the
// SAH cost the repair took off.
double predicted_saving(double share_ms, double sah_before, double sah_after) {
    return sah_before > 0 ? share_ms * std::max(0.0, 1 - sah_after / sah_before) : 0;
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

// Metrics are taken after the refit and its repairs because volume:G and sah:G judge the tree
// that rays will walk.
template <class Refit, class Repair, class Rebuild>
TreeStep MaintainedTree::step(int64_t frame, const RebuildPolicy& policy, bool force,
                              const BuildOptions& build, Refit&& refit_tree, Repair&& repair_tree,
                              Rebuild&& rebuild_tree) {
    TreeStep step;
    Stopwatch clock;
    sequence_builder_ = build.strategy;
    auto full_build = [&] {
        learn_from_kept_tree(frame);
        BuildOptions options = build;
        options.strategy = policy.rebuild_builder(history(frame), build.strategy);
        rebuild_tree(options);
        // A temporal tree may have been built on its window's first frame and refit to this one.
        step.metrics = built_frame_ == frame ? metrics_at_build_ : compute_metrics(bvh_);
        step.built = true;
    };
    const bool window_over = window_end_ >= 0 && frame > window_end_;
    if (force || !built() || frame < built_frame_ || window_over ||
        policy.rebuild_before_refit(history(frame))) {
        full_build();
    } else {
        refit_tree();
        repair_tree(step);
        if (policy.measures_tree()) {
            step.metrics = compute_metrics(bvh_);
            if (policy.rebuild_after_refit(history(frame, step.metrics))) full_build();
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
    sees_ahead_ = future != nullptr;
    render_end_ = future ? future->render_end : -1;
    auto repair_mesh_tree = [&](TreeStep& s) {
        Stopwatch clock;
        if (policy.partial_growth(history(frame)) > 0) fill_triangle_boxes(mesh, prim_boxes_);
        if (repair(frame, policy, prim_boxes_, clock.ms(), build, workspace, s))
            remake_trace_tree(trace_, bvh_, mesh);
    };
    return step(
        frame, policy, force || blurred(), build, [&] { refit(mesh); }, repair_mesh_tree,
        [&](const BuildOptions& options) {
            if (const uint32_t k = policy.rebuild_window(history(frame)))
                rebuild_temporal(frame, k, policy.temporal_window() > 0, *future, mesh, options,
                                 workspace);
            else
                rebuild(frame, mesh, options, workspace);
        });
}

TreeStep MaintainedTree::update(int64_t frame, const RebuildPolicy& policy, bool force,
                                const MotionMesh& mesh, const BuildOptions& build,
                                BuildWorkspace& workspace) {
    sees_ahead_ = false;
    render_end_ = -1;
    const bool other_kind = motion_.steps != mesh.steps() || !trace_.empty();
    auto repair_motion_tree = [&](TreeStep& s) {
        Stopwatch clock;
        if (policy.partial_growth(history(frame)) > 0) prim_boxes_ = motion_triangle_boxes(mesh);
        if (repair(frame, policy, prim_boxes_, clock.ms(), build, workspace, s))
            remake_motion_tree(motion_, bvh_, mesh);
    };
    return step(
        frame, policy, force || other_kind, build, [&] { refit_motion_tree(bvh_, motion_, mesh); },
        repair_motion_tree,
        [&](const BuildOptions& options) {
            window_end_ = -1;
            Stopwatch clock;
            trace_ = MeshTraceTree{};
            build_motion_tree(bvh_, motion_, mesh, options, workspace);
            after_build(frame, clock.ms(), options.strategy);
        });
}

TreeStep MaintainedTree::update(int64_t frame, const RebuildPolicy& policy,
                                std::span<const Aabb> boxes, const BuildOptions& build) {
    sees_ahead_ = false;
    render_end_ = -1;
    return step(
        frame, policy, false, build, [&] { refit(boxes); },
        [&](TreeStep& s) { repair(frame, policy, boxes, 0, build, own_workspace_, s); },
        [&](const BuildOptions& options) { rebuild(frame, boxes, options); });
}

// Each repair is timed on its own and its saving predicted from the SAH cost it took off, for
// auto; the metrics that prediction needs are taken only when auto decides.
bool MaintainedTree::repair(int64_t frame, const RebuildPolicy& policy,
                            std::span<const Aabb> prim_boxes, double boxes_ms,
                            const BuildOptions& build, BuildWorkspace& workspace, TreeStep& step) {
    const TreeHistory h = history(frame);
    bool reshaped = false;
    if (policy.rotates(h)) {
        Stopwatch clock;
        const RotateStats r = rotate_tree(bvh_, rotate_workspace_);
        learned_.rotate.on_use(clock.ms(),
                               predicted_saving(learned_.share_ms, r.sah_before, r.sah_after));
        step.rotations = r.rotations;
        reshaped = r.rotations > 0;
        if (reshaped) follow_rotations(subtree_quality_.at_build);
    }
    if (const double growth = policy.partial_growth(h); growth > 0) {
        Stopwatch clock;
        BuildOptions options = build;
        if (policy.builder()) options.strategy = *policy.builder();
        subtree_quality_.max_share = policy.partial_share(h);
        const SubtreeRebuildStats s = rebuild_degraded_subtrees(bvh_, prim_boxes, growth, options,
                                                                workspace, subtree_quality_);
        learned_.partial.on_use(boxes_ms + clock.ms(),
                                predicted_saving(learned_.share_ms, s.cost_before, s.cost_after));
        step.subtrees_rebuilt = s.subtrees;
        step.subtree_prims = s.prims;
        reshaped = reshaped || s.subtrees > 0;
    }
    return reshaped;
}

// Rotations lay the tree out again: each node's quality as built moves with it. (A rotated
// node's subtree holds other nodes now; its recorded quality stays that of its position.)
void MaintainedTree::follow_rotations(std::vector<float>& per_node) {
    const std::vector<uint32_t>& from = rotate_workspace_.order;
    if (per_node.size() != from.size()) return;
    std::vector<float>& moved = moved_quality_;
    moved.resize(from.size());
    for (size_t i = 0; i < from.size(); ++i) moved[i] = per_node[from[i]];
    per_node.swap(moved);
}

// Before a tree is replaced: how fast it degraded (its loss over the frames it was kept, as
// a T^2 / 2).
void MaintainedTree::learn_from_kept_tree(int64_t frame) {
    if (!built()) return;
    const double kept = double(frame - built_frame_);
    if (kept > 0 && cost_.lost_ms > 0)
        (built_ahead() ? learned_.temporal_degradation : learned_.degradation) =
            2 * cost_.lost_ms / (kept * kept);
}

void MaintainedTree::after_build(int64_t frame, double build_ms, SplitStrategy builder) {
    cost_.on_build(build_ms);
    BuildRecord& record = built_ahead()                    ? learned_.temporal
                          : builder == SplitStrategy::lbvh ? learned_.fast
                                                           : learned_.sah;
    record.on_build(build_ms);
    ++learned_.rotate.builds_since;
    ++learned_.partial.builds_since;
    built_with_ = builder;
    metrics_at_build_ = compute_metrics(bvh_);
    record_subtree_quality(bvh_, subtree_quality_);
    built_frame_ = frame;
}

void MaintainedTree::rebuild(int64_t frame, const TriangleMesh& mesh, const BuildOptions& build,
                             BuildWorkspace& workspace) {
    window_end_ = -1;
    Stopwatch clock;
    motion_ = MotionTraceTree{};
    rebuild_mesh_tree(bvh_, trace_, mesh, build, workspace);
    after_build(frame, clock.ms(), build.strategy);
}

void MaintainedTree::rebuild(int64_t frame, std::span<const Aabb> boxes,
                             const BuildOptions& build) {
    window_end_ = -1;
    Stopwatch clock;
    bvh_ = build_bvh(boxes, build);
    after_build(frame, clock.ms(), build.strategy);
}

void MaintainedTree::rebuild_temporal(int64_t frame, uint32_t k, bool aligned,
                                      const FutureBoxes& future, const TriangleMesh& mesh,
                                      const BuildOptions& build, BuildWorkspace& workspace) {
    Stopwatch clock;
    const int64_t window =
        aligned ? future.first_frame + (frame - future.first_frame) / k * k : frame;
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
    motion_ = MotionTraceTree{};
    remake_trace_tree(trace_, bvh_, mesh);
    window_end_ = end;
    after_build(start, clock.ms(), build.strategy);
    if (start != frame) refit(mesh);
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

void MaintainedTree::on_render(double render_ms, double tree_work_per_ray,
                               double frame_work_per_ray) {
    cost_.on_render(render_ms, tree_work_per_ray, frame_work_per_ray);
    learned_.share_ms =
        frame_work_per_ray > 0 ? render_ms * tree_work_per_ray / frame_work_per_ray : 0;
}

TreeHistory MaintainedTree::history(int64_t frame) const {
    TreeHistory h;
    h.frames_since_build = uint32_t(frame - built_frame_);
    h.cost = cost_;
    h.learned = learned_;
    h.sequence_builder = sequence_builder_;
    h.sees_ahead = sees_ahead_;
    if (render_end_ >= frame) h.frames_left = uint32_t(std::min<int64_t>(render_end_ - frame, ~0u));
    h.built_ahead = built_ahead();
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
