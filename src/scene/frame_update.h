#pragma once
// One step of the animation loop before rendering: deform every animated mesh to time t, then let
// the policy choose refit or rebuild for each mesh tree and for the tree over instances.
#include <cstdint>

#include <span>
#include "bvh/build.h"
#include "policy/policy.h"
#include "scene/frames_ahead.h"
#include "scene/scene.h"

namespace dr {

struct TreeFrameStats {
    uint32_t rebuilds = 0, refits = 0;  // over all trees of the scene this frame
    uint32_t topology_changes = 0;      // mesh-sequence frames of another topology (rebuilt)
    // The repairs of refit trees: rotations made, subtrees rebuilt and the primitives under them.
    uint32_t rotations = 0, subtrees_rebuilt = 0, subtree_prims = 0;
    double deform_ms = 0, build_ms = 0, refit_ms = 0;
    // Summed over the animated meshes' trees, after this frame's update, and their ratio to the
    // same sums right after each tree's last build.
    double sah_cost = 0, volume = 0, sah_ratio = 1, volume_ratio = 1;
};

// `ahead` lets a temporal:K policy build trees for the frames ahead; without it, such a policy
// rebuilds every K frames.
TreeFrameStats update_scene(Scene& scene, int64_t frame, float t, const RebuildPolicy& policy,
                            const BuildOptions& build, FramesAhead* ahead = nullptr);

// Moves an animated mesh across the shutter of the frame at time t: its positions and normals at
// each of shutter.steps steps (MeshObject::motion, step_normals). The deformers run once
// per step, each a pure function of its step's time; mesh.current is left at the first step.
void move_mesh_steps(MeshObject& obj, float t, const Shutter& shutter);

// A rendered frame's counted traversal work: its rays, their box and triangle tests in all, and
// those inside each mesh's trace tree, by mesh id (the rest are the top tree's).
struct FrameWork {
    uint64_t rays = 0, tests = 0;
    std::span<const uint64_t> mesh_tests;
};

// After rendering a frame: its measured render time and its work, from which the auto policy
// charges each tree its share of the time lost (TreeCost), per ray.
void record_render_cost(Scene& scene, double render_ms, const FrameWork& work);

// The world box of each instance: its mesh tree's root box through its transform.
Aabb instance_world_box(const Scene& scene, uint32_t instance);

}  // namespace dr
