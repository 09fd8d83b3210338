#pragma once
// Per-vertex keyframe files (MD2, MD3): how many keyframes the header gives, checked against the
// file's size (Assimp reads one frame per import and cannot say how many there are), and the
// frames a reader of them returns.
#include <glm/glm.hpp>
#include <string>
#include <vector>

#include "geom/mesh.h"

namespace dr {

// Keyframe 0's triangles and every keyframe's positions, in one order of vertices.
struct KeyframeSet {
    TriangleMesh first;  // triangles, and rest positions that are keyframe 0's
    std::vector<std::vector<glm::vec3>> shapes;
};

// True for ".md2" and ".md3" (a lower-case extension).
bool is_keyframe_format(const std::string& ext);

// The keyframe count in the header of the MD2 or MD3 file `path` (`ext` says which). Throws
// InputError naming the file when the header is short, of another format, or its frames are
// implausibly many or lie outside the file.
int keyframe_count(const std::string& path, const std::string& ext);

}  // namespace dr
