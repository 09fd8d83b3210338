#pragma once
// Recorded animation through Assimp: skinned characters with skeletal clips (.x, .fbx, .gltf,
// .glb, .dae) and per-vertex keyframed characters (.md2, .md3).
#include <memory>
#include <string>
#include <vector>

#include "anim/keyframes.h"
#include "anim/skinning.h"
#include "geom/mesh.h"

namespace dr {

struct ImportedAnimation {
    TriangleMesh mesh;                       // every mesh of the file, merged, bind pose
    std::shared_ptr<const anim::Skin> skin;  // joints, clips, weights; null without bones
    std::shared_ptr<const anim::KeyframeTrack> keyframes;  // per-vertex frames; null without
    std::vector<std::string> clip_names;                   // skeletal clips, in file order
};

// True for the extensions above: files whose own animation a mesh can play.
bool is_animation_file(const std::string& path);

// Throws InputError naming the file when it is missing, unreadable or has no triangles.
// `keyframe_fps` sets the time between per-vertex keyframes (MD2 has no timing of its own).
ImportedAnimation import_animation(const std::string& path, float keyframe_fps = 10.f);

}  // namespace dr
