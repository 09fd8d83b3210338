#pragma once
#include <string>

#include "geom/mesh.h"

namespace dr {

// Loads PLY, OBJ, OFF or STL through OpenMesh. Polygons are triangulated as fans (v0, vi, vi+1)
// in file order, so triangle ids run in the order faces appear in the file, including faces that
// OpenMesh's own topology would reject (non-manifold edges). Throws InputError naming the file.
TriangleMesh load_mesh(const std::string& path);

}  // namespace dr
