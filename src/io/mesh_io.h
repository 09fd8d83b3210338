#pragma once
#include <string>

#include "geom/mesh.h"

namespace dr {

// Loads PLY, OBJ, OFF or STL through OpenMesh. Polygons are triangulated as fans (v0, vi, vi+1)
// in file order, so triangle ids run in the order faces appear in the file, including faces that
// OpenMesh's own topology would reject (non-manifold edges). Throws InputError naming the file.
TriangleMesh load_mesh(const std::string& path);

// Loop subdivision through OpenMesh, `steps` times (each multiplies the triangle count by 4).
// Works on the rest pose; faces OpenMesh cannot link (non-manifold) are dropped, so triangle ids
// of the result are OpenMesh's. Throws InputError naming `source` if nothing is left.
TriangleMesh loop_subdivide(const TriangleMesh& mesh, int steps, const std::string& source);

}  // namespace dr
