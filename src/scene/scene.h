#pragma once
// A scene: meshes in their rest pose with their deformers and trees, instances that place them
// (sharing one bottom-level tree per mesh: the seed's InstanceObject), lights, a camera, and a
// top-level tree over the instances' world boxes.
#include <cstdint>
#include <functional>
#include <glm/glm.hpp>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "anim/deformer.h"
#include "anim/motion.h"
#include "bvh/build.h"
#include "geom/mesh.h"
#include "policy/maintained_tree.h"
#include "scene/camera.h"
#include "trace/mesh_trace_tree.h"
#include "trace/motion_trace_tree.h"

namespace dr {

struct Light {
    enum class Type { direct, point };
    Type type = Type::direct;
    glm::vec3 direction{0, 1, 0};  // direct: unit vector towards the light
    glm::vec3 position{0};         // point
    glm::vec3 color{1};
    float intensity = 1.f;  // point: radiant intensity, falling off with distance squared
};

// For smooth normals: the faces around each vertex, as compressed rows.
struct VertexFaces {
    std::vector<uint32_t> start;  // size vertex_count + 1
    std::vector<uint32_t> faces;
};

// A frame's exposure: from open to close, in frames relative to the frame's time. A frame whose
// shutter has length is blurred: each animated mesh is evaluated at `steps` evenly spaced times
// across it (step s at open + s / (steps - 1) * (close - open)), each vertex moving linearly
// between consecutive steps, and each sample traces at its own time in [0, 1] over the shutter.
// The bounds a sequence and the CLI check: a shutter reaches at most one frame either side of the
// frame's time, and more steps than this buy nothing over a frame's worth of motion.
inline constexpr int kMaxMotionSteps = 64;
inline constexpr int kMaxShutterFrames = 1;

struct Shutter {
    float open = 0.f, close = 0.f;
    int steps = 2;
    double fps = 24;  // the sequence's, to turn frames into seconds
    bool blurs() const { return close > open; }
    // The time of step s, in seconds, for a frame at time t.
    float step_time(float t, int s) const {
        const double f = double(s) / double(steps - 1);
        return float(double(t) + (double(open) + f * double(close - open)) / fps);
    }
};

// A blurred frame's per-step normals, indexed [step][vertex] (smooth) or [step][triangle]
// (faceted).
using StepNormals = std::vector<std::vector<glm::vec3>>;

struct MeshObject {
    std::string name;
    TriangleMesh mesh;
    anim::DeformerList deformers;
    anim::RestInfo rest_info{};
    glm::vec3 color{0.8f};
    bool smooth = true;
    VertexFaces vertex_faces;
    std::vector<glm::vec3> normals;  // per vertex (smooth) or per triangle (faceted)
    // Set on a blurred frame (Shutter::blurs) for an animated mesh: its positions at each step
    // of the shutter, and its normals recomputed from each step's positions. Empty otherwise.
    MotionMesh motion;
    StepNormals step_normals;
    // Mesh sequences: the mesh of a frame (its rest pose; deformers still apply on top). A
    // frame that is not the same topology as the last one (TriangleMesh::same_topology: other
    // faces or another vertex count) forces a rebuild.
    std::function<TriangleMesh(int frame)> frame_source;
    MaintainedTree tree;  // over the mesh's triangles, with the trace tree rays walk

    bool animated() const { return !deformers.empty() || frame_source; }
    bool blurred() const { return !motion.positions.empty(); }
};

// A transform in a hierarchy: world(node, t) = world(parent, t) * local(t), where local(t) is
// motion->at(t), or `local` when there is no motion.
struct TransformNode {
    int32_t parent = -1;  // an earlier node in Scene::nodes, or -1 (the world)
    glm::mat4 local{1};
    std::shared_ptr<const anim::TransformMotion> motion;
};

struct Instance {
    uint32_t mesh = 0;
    glm::mat4 to_world{1};
    glm::mat4 to_object{1};
    glm::mat3 normal_to_world{1};  // inverse transpose of to_world's upper 3x3
    int32_t node = -1;             // -1: to_world stays as set; else world(node, t) each frame
};

// The camera over time. Keyed parts replace the base's; then a rig (the world transform of node
// rig_node, else rig's) maps from and at as points and up as a direction.
struct CameraMotion {
    CameraSpec base;
    anim::Keys<glm::vec3> from, at, up;
    anim::Keys<float> fov;  // degrees
    int32_t rig_node = -1;
    std::shared_ptr<const anim::TransformMotion> rig;

    bool moves() const {
        return !from.empty() || !at.empty() || !up.empty() || !fov.empty() || rig_node >= 0 || rig;
    }
};

// A light's keyed direction (direct lights; normalised when evaluated) or position (point).
struct LightMotion {
    uint32_t light = 0;
    anim::Keys<glm::vec3> direction, position;
};

struct Scene {
    std::vector<MeshObject> meshes;
    std::vector<Instance> instances;
    std::vector<Light> lights;
    CameraSpec camera;
    glm::vec3 ambient{0.1f};
    glm::vec3 background{0.05f, 0.07f, 0.1f};
    MaintainedTree top;  // over the instances' world boxes: primitives are instance ids
    float scale = 1.f;   // the scene's diagonal: sets the shadow-ray offset
    // Shared by every mesh's rebuilds (one at a time), so that a tree rebuilt every frame
    // reuses memory instead of faulting in fresh pages; it stays at the largest mesh's size.
    BuildWorkspace build_workspace;
    std::vector<TransformNode> nodes;  // parents before children
    CameraMotion camera_motion;        // when it moves, camera is set from it each frame
    std::vector<LightMotion> light_motions;
    Shutter shutter;
};

// Fills in an instance's derived matrices from to_world.
void set_transform(Instance& inst, const glm::mat4& to_world);
// The world transform of every node at t, in the order of Scene::nodes.
std::vector<glm::mat4> node_worlds(const std::vector<TransformNode>& nodes, float t);
// The camera at t: camera_motion evaluated, or the fixed camera when it does not move.
CameraSpec camera_at(const Scene& scene, const std::vector<glm::mat4>& worlds, float t);
// Sets every moving instance's transform, the camera and the lights to time t.
void pose_scene(Scene& scene, float t);
// Builds vertex_faces and sizes normals; call once a mesh object is loaded.
void prepare_mesh_object(MeshObject& obj);
// Recomputes normals from current positions: area-weighted face normals summed per vertex in a
// fixed order, so the result is the same for any thread count.
void update_normals(MeshObject& obj);
// The same normals of `positions` (one per vertex of obj.mesh) into `out`, sized as obj.normals.
void compute_normals(const MeshObject& obj, std::span<const glm::vec3> positions,
                     std::vector<glm::vec3>& out);

}  // namespace dr
