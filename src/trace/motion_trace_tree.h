#pragma once
// What blurred rays walk: a mesh over a shutter, S >= 2 time steps of its vertices, each vertex
// moving linearly between consecutive steps (geom/motion_time.h says where a time falls).
//
// Layout. The binary tree is built over each triangle's box united over all steps, so the tree's
// contract and the validator apply to it unchanged, and collapsed to the 8-wide tree as a static
// mesh's is (its union boxes, first and count). Beside it, per wide node and step, the slots'
// boxes at that step (StepSlots), a node's steps side by side, and per packet and step, the
// leaf's triangles at that step, a packet's steps side by side: a ray at a time between steps s
// and s + 1 reads two neighbouring rows of each, interpolates a slot's box (conservatively
// widened, motion_walk.h) and a leaf's vertices, and runs the static slab and watertight tests.
#include <cstdint>
#include <glm/glm.hpp>
#include <vector>

#include "bvh/build.h"
#include "bvh/bvh.h"
#include "geom/aabb.h"
#include "trace/triangle_packet.h"
#include "trace/wide_bvh.h"

namespace dr {

struct MotionMesh {
    std::vector<glm::uvec3> indices;
    std::vector<std::vector<glm::vec3>> positions;  // [step][vertex]
    int steps() const { return int(positions.size()); }
    size_t triangle_count() const { return indices.size(); }
};

// A wide node's slot boxes at one step, as WideNode's rows (unused slots: the empty box).
struct alignas(64) StepSlots {
    float lo[3][kWidth];
    float hi[3][kWidth];
};

struct MotionTraceTree {
    int steps = 0;
    WideBvh wide;  // union boxes; a leaf slot's `first` is its first packet (before steps)
    std::vector<StepSlots> step_slots;    // [wide node * steps + step]
    std::vector<TrianglePacket> packets;  // [packet * steps + step]
    std::vector<Aabb> node_steps;         // [binary node * steps + step]: every node's step boxes
    std::vector<glm::uvec3> leaf_tris;    // mesh.indices[bvh.prims[i]], as MeshTraceTree's
    uint64_t id = 0;                      // new for every make, never 0 once made

    bool empty() const { return wide.empty(); }
    const StepSlots* slots_at(uint32_t node, int segment) const {
        return &step_slots[size_t(node) * size_t(steps) + size_t(segment)];
    }
    const TrianglePacket* packet_at(uint32_t packet, int segment) const {
        return &packets[size_t(packet) * size_t(steps) + size_t(segment)];
    }
};

// Throws InputError unless the mesh has at least two steps, each with the same vertex count, and
// every index names a vertex.
void check_motion_mesh(const MotionMesh& mesh);
// Each triangle's canonical box united over every step: the binary tree's primitive boxes.
std::vector<Aabb> motion_triangle_boxes(const MotionMesh& mesh);

// Builds `bvh` over the union boxes and derives `tree` from it.
void build_motion_tree(Bvh& bvh, MotionTraceTree& tree, const MotionMesh& mesh,
                       const BuildOptions& options, BuildWorkspace& workspace);
// Derives `tree` from a binary tree built over motion_triangle_boxes(mesh) (keeping its storage).
void remake_motion_tree(MotionTraceTree& tree, const Bvh& bvh, const MotionMesh& mesh);
// Exact: the binary boxes equal a fresh build's union boxes, each step's boxes equal a fresh
// build's boxes for that step, bit for bit; the packets hold every step's vertices. In parallel
// over subtrees as refit_mesh_tree; allocates nothing once built. The mesh keeps its topology and
// step count.
void refit_motion_tree(Bvh& bvh, MotionTraceTree& tree, const MotionMesh& mesh);
// Binary node `binary_node`'s box at `step`, as the tree keeps it.
Aabb step_box_of_node(const MotionTraceTree& tree, const Bvh& bvh, uint32_t binary_node, int step);

}  // namespace dr
