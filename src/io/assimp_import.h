#pragma once
// Import through Assimp: skinned characters with skeletal clips, node-animated and static scenes
// (.x, .fbx, .gltf, .glb, .dae), and MD2 keyframes, one import per keyframe.
#include <string>
#include <vector>

#include "anim/curve.h"
#include "io/anim_import.h"
#include "io/keyframe_header.h"

namespace dr {

// Every mesh of the file merged and welded, with a skin when the file has bones or node
// animation. Throws InputError naming the file when Assimp cannot read it or it holds non-finite
// or out-of-range data; the caller checks the merged mesh itself.
ImportedAnimation import_with_assimp(const std::string& path);

// A file's node hierarchy with each mesh kept whole in its own space, for playing node animation
// as moving instances.
struct SceneNode {
    std::string name;
    int32_t parent = -1;  // an earlier node, or -1
    glm::mat4 local{1};   // the static transform
};
// One node's keys in one clip. A part the file leaves unkeyed holds the static transform's part.
struct NodeChannel {
    int32_t node = 0;
    anim::Keys<glm::vec3> translate, scale;
    anim::RotationKeys rotate;
};
struct NodeClip {
    std::string name;
    float duration = 0.f;  // seconds
    std::vector<NodeChannel> channels;
};
struct ImportedScene {
    std::vector<TriangleMesh> meshes;  // welded, in mesh space
    std::vector<std::string> mesh_names;
    std::vector<SceneNode> nodes;                          // parents before children
    std::vector<std::pair<uint32_t, int32_t>> placements;  // (mesh, node)
    std::vector<NodeClip> clips;
};

// Throws InputError naming the file when Assimp cannot read it, it holds non-finite data, no
// triangles, or meshes with bones or shape keys (those play through the merged import).
ImportedScene import_scene_with_assimp(const std::string& path);

// The MD2 file's `frames` keyframes (the count keyframe_count gave), unwelded. Throws
// InputError naming the file unless every keyframe has keyframe 0's triangles.
KeyframeSet read_md2(const std::string& path, int frames);

}  // namespace dr
