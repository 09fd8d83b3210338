#pragma once
// Import through Assimp: skinned characters with skeletal clips, node-animated and static scenes
// (.x, .fbx, .gltf, .glb, .dae), and MD2 keyframes, one import per keyframe.
#include <string>

#include "io/anim_import.h"
#include "io/keyframe_header.h"

namespace dr {

// Every mesh of the file merged and welded, with a skin when the file has bones or node
// animation. Throws InputError naming the file when Assimp cannot read it or it holds non-finite
// or out-of-range data; the caller checks the merged mesh itself.
ImportedAnimation import_with_assimp(const std::string& path);

// The MD2 file's `frames` keyframes (the count keyframe_count gave), unwelded. Throws
// InputError naming the file unless every keyframe has keyframe 0's triangles.
KeyframeSet read_md2(const std::string& path, int frames);

}  // namespace dr
