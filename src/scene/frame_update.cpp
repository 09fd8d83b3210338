#include "scene/frame_update.h"

#include "base/stopwatch.h"

namespace dr {

namespace {

void count(TreeFrameStats& s, const TreeStep& step) {
    (step.built ? s.rebuilds : s.refits) += 1;
    (step.built ? s.build_ms : s.refit_ms) += step.ms;
    s.rotations += step.rotations;
    s.subtrees_rebuilt += step.subtrees_rebuilt;
    s.subtree_prims += step.subtree_prims;
}

// The top tree's leaves hold one instance each: testing an instance is a whole walk of its mesh
// tree, worth a box test of its own.
void update_top(Scene& scene, int64_t frame, const RebuildPolicy& policy, const BuildOptions& build,
                TreeFrameStats& stats) {
    std::vector<Aabb> boxes(scene.instances.size());
    for (uint32_t i = 0; i < boxes.size(); ++i) boxes[i] = instance_world_box(scene, i);
    BuildOptions one_per_leaf = build;
    one_per_leaf.leaf_size = 1;
    count(stats, scene.top.update(frame, policy, boxes, one_per_leaf));
}

// Replaces the rest pose with this frame's file; true when it is not the same topology as the
// last one (other faces, or another vertex count), which remakes the per-vertex data.
bool load_frame_mesh(MeshObject& obj, int64_t frame) {
    TriangleMesh m = obj.frame_source(int(frame));
    const bool changed = !m.same_topology(obj.mesh);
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

// Moves a mesh to this frame: its sequence's mesh, its deformers, its normals. True when the
// frame brought another topology, which the tree cannot be refit to.
bool move_mesh(MeshObject& obj, int64_t frame, float t, TreeFrameStats& stats) {
    Stopwatch deform_clock;
    const bool new_topology = obj.frame_source && load_frame_mesh(obj, frame);
    stats.topology_changes += new_topology;
    if (obj.animated())
        anim::deform(obj.mesh.rest, obj.rest_info, obj.deformers, t, obj.mesh.current);
    update_normals(obj);
    stats.deform_ms += deform_clock.ms();
    return new_topology;
}

// The frames ahead of a moving mesh, for a temporal policy; null for a mesh that does not move,
// which is built once, as under any policy.
const FutureBoxes* future_of(const MeshObject& obj, int64_t frame, FramesAhead* ahead,
                             FutureBoxes& future) {
    if (!ahead || !obj.animated()) return nullptr;
    future = {ahead->first_frame(), ahead->last_frame(),
              [&obj, frame, ahead](std::span<const int64_t> frames) {
                  return ahead->boxes(obj, frame, frames);
              },
              ahead->render_end};
    return &future;
}

// A mesh's step of the frame: moved across the shutter into its motion tree when the frame is
// blurred and the mesh animated, else moved to t into its sharp tree.
TreeStep update_mesh(Scene& scene, MeshObject& obj, int64_t frame, float t,
                     const RebuildPolicy& policy, const BuildOptions& build, FramesAhead* ahead,
                     TreeFrameStats& stats) {
    if (scene.shutter.blurs() && obj.animated()) {
        Stopwatch deform_clock;
        move_mesh_steps(obj, t, scene.shutter);
        stats.deform_ms += deform_clock.ms();
        return obj.tree.update(frame, policy, false, obj.motion, build, scene.build_workspace);
    }
    obj.motion = MotionMesh{};
    obj.step_normals.clear();
    FutureBoxes future;
    const bool new_topology = move_mesh(obj, frame, t, stats);
    return obj.tree.update(frame, policy, new_topology, obj.mesh, build, scene.build_workspace,
                           future_of(obj, frame, ahead, future));
}

}  // namespace

void move_mesh_steps(MeshObject& obj, float t, const Shutter& shutter) {
    const size_t steps = size_t(shutter.steps);
    if (obj.motion.indices.size() != obj.mesh.indices.size()) obj.motion.indices = obj.mesh.indices;
    obj.motion.positions.resize(steps);
    obj.step_normals.resize(steps);
    for (size_t s = 0; s < steps; ++s) {
        std::vector<glm::vec3>& p = obj.motion.positions[s];
        p.resize(obj.mesh.rest.size());
        anim::deform(obj.mesh.rest, obj.rest_info, obj.deformers, shutter.step_time(t, int(s)), p);
        compute_normals(obj, p, obj.step_normals[s]);
    }
    obj.mesh.current = obj.motion.positions[0];
}

void record_render_cost(Scene& scene, double render_ms, const FrameWork& frame) {
    const double rays = double(std::max<uint64_t>(frame.rays, 1));
    const double frame_work = double(frame.tests) / rays;
    uint64_t in_meshes = 0;
    for (size_t i = 0; i < scene.meshes.size(); ++i) {
        const uint64_t work = i < frame.mesh_tests.size() ? frame.mesh_tests[i] : 0;
        in_meshes += work;
        MeshObject& obj = scene.meshes[i];
        if (obj.animated()) obj.tree.on_render(render_ms, double(work) / rays, frame_work);
    }
    scene.top.on_render(render_ms, double(frame.tests - in_meshes) / rays, frame_work);
}

Aabb instance_world_box(const Scene& scene, uint32_t instance) {
    const Instance& inst = scene.instances[instance];
    const Aabb local = scene.meshes[inst.mesh].tree.bvh().bounds();
    Aabb world;
    for (int c = 0; c < 8; ++c) {
        const glm::vec3 p((c & 1) ? local.max.x : local.min.x, (c & 2) ? local.max.y : local.min.y,
                          (c & 4) ? local.max.z : local.min.z);
        world.grow(glm::vec3(inst.to_world * glm::vec4(p, 1.f)));
    }
    return world.canonical();
}

TreeFrameStats update_scene(Scene& scene, int64_t frame, float t, const RebuildPolicy& policy,
                            const BuildOptions& build, FramesAhead* ahead) {
    TreeFrameStats stats;
    pose_scene(scene, t);
    double sah_at_build = 0, volume_at_build = 0;
    for (MeshObject& obj : scene.meshes) {
        if (!obj.animated() && obj.tree.built()) continue;
        const TreeStep step = update_mesh(scene, obj, frame, t, policy, build, ahead, stats);
        count(stats, step);
        if (!obj.animated()) continue;
        stats.sah_cost += step.metrics.sah_cost;
        stats.volume += step.metrics.total_volume;
        sah_at_build += obj.tree.metrics_at_build().sah_cost;
        volume_at_build += obj.tree.metrics_at_build().total_volume;
    }
    if (sah_at_build > 0) stats.sah_ratio = stats.sah_cost / sah_at_build;
    if (volume_at_build > 0) stats.volume_ratio = stats.volume / volume_at_build;
    update_top(scene, frame, policy, build, stats);
    return stats;
}

}  // namespace dr
