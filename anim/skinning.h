#pragma once
// Linear blend skinning: a skeleton of joints, keyframed joint transforms interpolated per frame
// (lerp for translation and scale, slerp for rotation), and up to four weighted joints per vertex.
#include <glm/glm.hpp>
#include <glm/gtc/quaternion.hpp>
#include <memory>
#include <string>
#include <vector>

#include "anim/deformer.h"
#include "anim/playback.h"
#include "geom/mesh.h"

namespace dr::anim {

struct Joint {
    std::string name;
    int parent = -1;            // an earlier joint, or -1 for a root
    glm::mat4 rest_local{1};    // transform relative to the parent when no channel drives it
    glm::mat4 inverse_bind{1};  // mesh space -> this joint's space at bind time
};

// Keys of one joint: each list sorted by time (clip seconds); an empty list keeps the rest value.
struct Channel {
    std::vector<float> position_times, rotation_times, scale_times;
    std::vector<glm::vec3> positions, scales;
    std::vector<glm::quat> rotations;
    bool empty() const { return positions.empty() && rotations.empty() && scales.empty(); }
};

struct Clip {
    std::string name;
    float duration = 0.f;           // clip seconds
    std::vector<Channel> channels;  // one per joint (may be empty)
};

struct VertexWeights {
    glm::uvec4 joint{0};
    glm::vec4 weight{0};  // sums to 1
};

struct Skin {
    std::vector<Joint> joints;  // parents before children
    std::vector<Clip> clips;
    std::vector<VertexWeights> weights;  // one per mesh vertex
};

// Skinning matrices (global joint transform * inverse bind) of every joint at a clip time.
std::vector<glm::mat4> pose(const Skin& skin, const Clip& clip, float clip_time);

// Keeps the four largest weights of each vertex and normalises them to sum to 1; a vertex with no
// weight is bound fully to `fallback_joint`.
VertexWeights normalized_weights(std::vector<std::pair<uint32_t, float>> influences,
                                 uint32_t fallback_joint);

// The skinning deformer; replaces positions with the skinned rest pose (it reads `rest`, so it
// belongs first in a deform list).
std::unique_ptr<Deformer> make_skinning(std::shared_ptr<const Skin> skin, int clip,
                                        const Playback& playback,
                                        std::vector<glm::vec3> rest_positions);

// A procedural rig for any mesh: `bones` joints in a chain along the rest pose's longest axis,
// smooth weights (each vertex shared by its two nearest joints), and one looping clip in which
// every joint rotates by amplitude * sin(2*pi*(frequency*t - k/bones)) about the axis
// perpendicular to the chain and to `bend_axis`: a travelling bend.
struct ChainRigParams {
    int bones = 6;
    float amplitude = 0.3f;  // radians per joint
    float frequency = 0.5f;  // Hz
    int bend_axis = -1;      // the axis points bend towards; -1: the rest pose's second longest
};
Skin make_chain_rig(const TriangleMesh& mesh, const ChainRigParams& params);

}  // namespace dr::anim
