#include "scene/frame_update.h"

#include "base/stopwatch.h"
#include "bvh/mesh_bvh.h"
#include "trace/mesh_trace_tree.h"

namespace dr {

namespace {

struct TreeStep {
    bool built = false;
    double ms = 0;
    TreeMetrics metrics;  // the tree's, after this step
};

// Chooses refit or rebuild for one tree. `refit_tree` and `build_tree` do the work; metrics are
// taken after the refit because volume:G and sah:G judge the refit tree.
template <class Refit, class Build>
TreeStep step_tree(Bvh& bvh, TreeMetrics& at_build, int64_t& built_frame, TreeCost& cost,
                   int64_t frame, const RebuildPolicy& policy, bool force, Refit&& refit_tree,
                   Build&& build_tree) {
    TreeStep step;
    Stopwatch clock;
    auto build = [&] {
        Stopwatch build_clock;
        build_tree();
        cost.on_build(build_clock.ms());
        at_build = compute_metrics(bvh);
        step.metrics = at_build;
        built_frame = frame;
        step.built = true;
    };
    TreeHistory h;
    h.frames_since_build = uint32_t(frame - built_frame);
    h.cost = cost;
    if (force || built_frame < 0 || frame < built_frame || policy.rebuild_before_refit(h)) {
        build();
    } else {
        refit_tree();
        if (policy.measures_tree()) {
            step.metrics = compute_metrics(bvh);
            const TreeMetrics& m = step.metrics;
            // A flat mesh (a sheet) has no volume; its boxes' summed area measures it instead.
            h.volume_ratio = at_build.total_volume > 0 ? m.total_volume / at_build.total_volume
                             : at_build.total_area > 0 ? m.total_area / at_build.total_area
                                                       : 1;
            h.sah_ratio = at_build.sah_cost > 0 ? m.sah_cost / at_build.sah_cost : 1;
            if (policy.rebuild_after_refit(h)) build();
        }
    }
    step.ms = clock.ms();
    // Outside the timed part, as before: only volume:G and sah:G need the refit tree's metrics
    // to decide, but the caller always needs them.
    if (!step.built && !policy.measures_tree()) step.metrics = compute_metrics(bvh);
    return step;
}

// A tree whose boxes are exactly as built cannot have degraded, whatever the frame's work did.
// (The SAH cost alone would not do: it is relative to the root box, so a mesh flying apart
// evenly keeps it while its traversal work grows.)
bool changed_since_build(const TreeMetrics& now, const TreeMetrics& at_build) {
    return now.total_volume != at_build.total_volume || now.total_area != at_build.total_area ||
           now.sah_cost != at_build.sah_cost;
}

void count(TreeFrameStats& s, const TreeStep& step) {
    (step.built ? s.rebuilds : s.refits) += 1;
    (step.built ? s.build_ms : s.refit_ms) += step.ms;
}

void update_top(Scene& scene, int64_t frame, const RebuildPolicy& policy, const BuildOptions& build,
                TreeFrameStats& stats, TreeMetrics& at_build, int64_t& built_frame) {
    auto world_boxes = [&] {
        std::vector<Aabb> boxes(scene.instances.size());
        for (uint32_t i = 0; i < boxes.size(); ++i) boxes[i] = instance_world_box(scene, i);
        return boxes;
    };
    const TreeStep step = step_tree(
        scene.top, at_build, built_frame, scene.top_cost, frame, policy, false,
        [&] {
            refit_with_leaf_bounds(scene.top, [&](std::span<const uint32_t> ids, size_t) {
                Aabb box;
                for (uint32_t i : ids) box.grow(instance_world_box(scene, i));
                return box;
            });
        },
        [&] { scene.top = build_bvh(world_boxes(), build); });
    count(stats, step);
    scene.top_cost.degraded = changed_since_build(step.metrics, at_build);
}

// Replaces the rest pose with this frame's file; true when its faces differ from the last ones.
bool load_frame_mesh(MeshObject& obj, int64_t frame) {
    TriangleMesh m = obj.frame_source(int(frame));
    const bool changed = m.indices != obj.mesh.indices;
    obj.mesh.rest = std::move(m.rest);
    obj.mesh.current.resize(obj.mesh.rest.size());
    if (changed) {
        obj.mesh.indices = std::move(m.indices);
        prepare_mesh_object(obj);
    } else {
        obj.rest_info = anim::measure_rest(obj.mesh.rest);
    }
    return changed;
}

}  // namespace

void record_render_cost(Scene& scene, double render_ms, double work_per_ray) {
    for (MeshObject& obj : scene.meshes)
        if (obj.animated()) obj.cost.on_render(render_ms, work_per_ray);
    scene.top_cost.on_render(render_ms, work_per_ray);
}

Aabb instance_world_box(const Scene& scene, uint32_t instance) {
    const Instance& inst = scene.instances[instance];
    const Aabb local = scene.meshes[inst.mesh].bvh.bounds();
    Aabb world;
    for (int c = 0; c < 8; ++c) {
        const glm::vec3 p((c & 1) ? local.max.x : local.min.x, (c & 2) ? local.max.y : local.min.y,
                          (c & 4) ? local.max.z : local.min.z);
        world.grow(glm::vec3(inst.to_world * glm::vec4(p, 1.f)));
    }
    return world.canonical();
}

TreeFrameStats update_scene(Scene& scene, int64_t frame, float t, const RebuildPolicy& policy,
                            const BuildOptions& build) {
    TreeFrameStats stats;
    double sah_at_build = 0, volume_at_build = 0;
    for (MeshObject& obj : scene.meshes) {
        const bool first = obj.built_frame < 0;
        if (!obj.animated() && !first) continue;
        Stopwatch deform_clock;
        const bool new_topology = obj.frame_source && load_frame_mesh(obj, frame);
        stats.topology_changes += new_topology;
        if (obj.animated())
            anim::deform(obj.mesh.rest, obj.rest_info, obj.deformers, t, obj.mesh.current);
        update_normals(obj);
        stats.deform_ms += deform_clock.ms();
        const TreeStep step = step_tree(
            obj.bvh, obj.metrics_at_build, obj.built_frame, obj.cost, frame, policy, new_topology,
            [&] { refit_mesh_tree(obj.bvh, obj.trace, obj.mesh); },
            [&] {
                rebuild_bvh(obj.bvh, obj.mesh, build, scene.build_workspace);
                remake_trace_tree(obj.trace, obj.bvh, obj.mesh);
            });
        count(stats, step);
        if (!obj.animated()) continue;
        const TreeMetrics& m = step.metrics;
        obj.cost.degraded = changed_since_build(m, obj.metrics_at_build);
        stats.sah_cost += m.sah_cost;
        stats.volume += m.total_volume;
        sah_at_build += obj.metrics_at_build.sah_cost;
        volume_at_build += obj.metrics_at_build.total_volume;
    }
    if (sah_at_build > 0) stats.sah_ratio = stats.sah_cost / sah_at_build;
    if (volume_at_build > 0) stats.volume_ratio = stats.volume / volume_at_build;
    update_top(scene, frame, policy, build, stats, scene.top_metrics_at_build,
               scene.top_built_frame);
    return stats;
}

}  // namespace dr
