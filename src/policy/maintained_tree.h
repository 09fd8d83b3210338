#pragma once
// One tree kept up to date through an animation, the same object for every mesh tree and for the
// top tree over instances. It owns the binary tree, the trace tree derived from it (mesh trees
// only: the top tree's stays empty, since rays walk the top tree's binary one), the tree's
// metrics and frame at its last build, and the auto policy's measured costs. `update` asks the
// policy, through `history`, whether to refit or rebuild, and does it.
#include <cstdint>
#include <functional>
#include <span>
#include <vector>

#include "bvh/build.h"
#include "bvh/bvh.h"
#include "bvh/metrics.h"
#include "bvh/rotate.h"
#include "bvh/subtree_rebuild.h"
#include "geom/mesh.h"
#include "policy/policy.h"
#include "trace/mesh_trace_tree.h"
#include "trace/motion_trace_tree.h"

namespace dr {

// What one update did to a tree.
struct TreeStep {
    bool built = false;
    double ms = 0;           // the refit, its repairs, the metrics a rule needed, and any build
    uint32_t rotations = 0;  // by `rotate`
    uint32_t subtrees_rebuilt = 0;  // by `partial:G`
    uint32_t subtree_prims = 0;     // the primitives under those subtrees
    TreeMetrics metrics;            // the tree's, after this step
};

// What a tree built for the frames ahead (the temporal:K rule) needs from the frame loop.
struct FutureBoxes {
    int64_t first_frame = 0;  // windows start at first_frame + m * K
    int64_t last_frame = 0;   // and end there at the latest
    // The primitives' boxes at `frames`, in order; fewer when a topology change cuts them short.
    std::function<std::span<const std::span<const Aabb>>(std::span<const int64_t> frames)> boxes;
    // The last frame this process renders (negative: not known), for auto: a rebuild that the
    // frames left cannot repay is not made.
    int64_t render_end = -1;
};

// The frames a temporal tree samples: `samples` frames spread evenly over [start, end], both
// included (fewer when the window is shorter), start first.
std::vector<int64_t> window_samples(int64_t start, int64_t end, uint32_t samples);

class MaintainedTree {
  public:
    // A mesh tree over `mesh`'s triangles, with its trace tree. `force` rebuilds whatever the
    // policy says: the mesh's topology changed, so the tree cannot be refit to it.
    // With `future`, builds are temporal when the policy says (rebuild_window).
    TreeStep update(int64_t frame, const RebuildPolicy& policy, bool force,
                    const TriangleMesh& mesh, const BuildOptions& build, BuildWorkspace& workspace,
                    const FutureBoxes* future = nullptr);
    // A blurred mesh's tree over the shutter: the binary tree over each triangle's box united
    // over the steps, with the motion trace tree rays walk at their times. The policy judges the
    // union-box tree (docs/design.md), whose repairs remake the motion tree; it makes no
    // temporal builds. A tree that was sharp, or of another step count, is rebuilt.
    TreeStep update(int64_t frame, const RebuildPolicy& policy, bool force, const MotionMesh& mesh,
                    const BuildOptions& build, BuildWorkspace& workspace);
    // The top tree over `boxes` (one per instance, by instance id); it has no trace tree.
    TreeStep update(int64_t frame, const RebuildPolicy& policy, std::span<const Aabb> boxes,
                    const BuildOptions& build);

    // The tree and its trace tree made anew for this frame, and its build bookkeeping reset.
    void rebuild(int64_t frame, const TriangleMesh& mesh, const BuildOptions& build,
                 BuildWorkspace& workspace);
    void rebuild(int64_t frame, std::span<const Aabb> boxes, const BuildOptions& build);
    // A tree built for the frames ahead: over min(k, kTemporalSamples) frames of the window of
    // k frames holding `frame`, clamped to the last frame, and refit to `mesh`. A tree built
    // before is rebuilt from `frame` on; a first build starts at its window's first frame, so a
    // process that starts inside a window builds the tree one that started before it built.
    // Without any sample of the mesh's topology it is an ordinary build.
    // With `aligned` false the window starts at `frame` (auto's windows, which it sizes itself).
    void rebuild_temporal(int64_t frame, uint32_t k, bool aligned, const FutureBoxes& future,
                          const TriangleMesh& mesh, const BuildOptions& build,
                          BuildWorkspace& workspace);
    // The same tree's boxes (and trace tree) made to bound the primitives where they are now.
    void refit(const TriangleMesh& mesh);
    void refit(std::span<const Aabb> boxes);

    // What a rule sees before this frame's refit, and after it once the refit tree measures `now`.
    TreeHistory history(int64_t frame) const;
    TreeHistory history(int64_t frame, const TreeMetrics& now) const;

    // After rendering a frame: the traversal work per ray inside this tree, and the whole
    // frame's, for the auto policy's lost time (TreeCost::on_render).
    void on_render(double render_ms, double tree_work_per_ray, double frame_work_per_ray);

    bool built() const { return built_frame_ >= 0; }
    int64_t built_frame() const { return built_frame_; }  // -1 before the first build
    const TreeMetrics& metrics_at_build() const { return metrics_at_build_; }
    const TreeCost& cost() const { return cost_; }
    const AutoRecord& learned() const { return learned_; }
    SplitStrategy built_with() const { return built_with_; }
    bool built_ahead() const { return window_end_ >= 0; }  // for the frames ahead
    const Bvh& bvh() const { return bvh_; }
    const MeshTraceTree& trace() const { return trace_; }
    // A blurred mesh's: non-empty once update has been given a MotionMesh.
    const MotionTraceTree& motion() const { return motion_; }
    bool blurred() const { return !motion_.empty(); }
    // For damaging the tree on purpose (the sweep's self-check); nothing else writes it.
    MeshTraceTree& trace() { return trace_; }

  private:
    template <class Refit, class Repair, class Rebuild>
    TreeStep step(int64_t frame, const RebuildPolicy& policy, bool force, const BuildOptions& build,
                  Refit&& refit_tree, Repair&& repair_tree, Rebuild&& rebuild_tree);
    // The policy's repairs of the refit tree over its primitives' current boxes (which took
    // `boxes_ms` to compute, a part of the subtree rebuilds' cost); true when the tree's shape
    // changed, so that a trace tree derived from it must be made again.
    bool repair(int64_t frame, const RebuildPolicy& policy, std::span<const Aabb> prim_boxes,
                double boxes_ms, const BuildOptions& build, BuildWorkspace& workspace,
                TreeStep& step);
    void follow_rotations(std::vector<float>& per_node);
    void learn_from_kept_tree(int64_t frame);
    void after_build(int64_t frame, double build_ms, SplitStrategy builder);

    Bvh bvh_;
    MeshTraceTree trace_;     // derived from bvh_ after every build and refit: what rays walk
    MotionTraceTree motion_;  // instead of trace_ for a blurred mesh
    TreeMetrics metrics_at_build_;
    int64_t built_frame_ = -1;
    int64_t window_end_ = -1;  // a temporal tree's last frame; -1 for any other tree
    bool sees_ahead_ = false;  // the last update could build for the frames ahead
    int64_t render_end_ = -1;  // the last update's FutureBoxes::render_end
    TreeCost cost_;
    AutoRecord learned_;  // kept across builds
    SplitStrategy built_with_ = SplitStrategy::sah;
    SplitStrategy sequence_builder_ = SplitStrategy::sah;  // the last update's
    // The repairs' own memory, kept between frames so that they allocate nothing once warm.
    RotateWorkspace rotate_workspace_;
    SubtreeQuality subtree_quality_;    // each subtree's cost as built, for partial:G
    std::vector<float> moved_quality_;  // the same, following a rotation's new layout
    std::vector<Aabb> prim_boxes_;      // a mesh tree's triangle boxes, for partial:G
    BuildWorkspace own_workspace_;      // the top tree's subtree builds (mesh trees share one)
};

}  // namespace dr
