#pragma once
// What Assimp 5.2 drops of a glTF 2 file's animation: each sampler's interpolation (STEP,
// LINEAR, CUBICSPLINE) and a cubic spline's tangents. Read here straight from the file's JSON and
// buffers (.gltf with embedded or external buffers, or .glb), so that keys play as the file says.
#include <string>
#include <vector>

#include "anim/curve.h"

namespace dr {

struct GltfChannel {
    int node = -1;
    std::string node_name;  // as Assimp names it: the node's name, else "nodes[i]"
    std::string path;       // "translation", "rotation", "scale" or "weights"
    anim::Interpolation interpolation = anim::Interpolation::linear;
    int width = 0;              // floats per value: 3, 4, or the number of morph targets
    std::vector<float> times;   // seconds, as the file has them
    std::vector<float> values;  // per key `width` floats; cubic: in-tangent, value, out-tangent
};

struct GltfAnimation {
    std::string name;
    std::vector<GltfChannel> channels;  // only those read in full; others are left to Assimp
};

// The file's animations in file order (Assimp's order), or nothing for a file that is not glTF 2.
// Throws InputError naming the file when its JSON or buffers are malformed.
std::vector<GltfAnimation> read_gltf_animations(const std::string& path);

// The channel of animation `a` that moves `path` of the node Assimp calls `node_name`, or null.
const GltfChannel* find_gltf_channel(const std::vector<GltfAnimation>& animations, size_t a,
                                     const std::string& node_name, const std::string& path);

// The channel as keys: Keys<glm::vec3> (translation, scale), RotationKeys (rotation, values as
// x, y, z, w) or Keys<std::vector<float>> (weights).
anim::Keys<glm::vec3> vec3_keys(const GltfChannel& c);
anim::RotationKeys rotation_keys(const GltfChannel& c);
anim::Keys<std::vector<float>> weight_keys(const GltfChannel& c);

}  // namespace dr
