#pragma once
// MD3 files are read here, not through Assimp: Assimp's MD3 loader (5.2 and later) checks
// AI_CONFIG_IMPORT_MD3_KEYFRAME against the frame count but always returns frame 0's vertices.
// Like Assimp, z-up becomes y-up and triangles are flipped.
#include <string>

#include "io/keyframe_header.h"

namespace dr {

// Every surface of the MD3 file `path`, merged, in each of its `frames` keyframes (the count
// keyframe_count gave). Throws InputError naming the file when a surface is corrupt or lies
// outside the file.
KeyframeSet read_md3(const std::string& path, int frames);

}  // namespace dr
