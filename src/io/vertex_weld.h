#pragma once
// Welding of imported vertices. Importers split vertices at normal and texture seams; this
// renderer recomputes normals from shared vertices, so vertices whose rows (everything that
// decides where they go, in every frame) are equal are merged. Triangle order is kept; vertices
// keep first-use order.
#include <glm/glm.hpp>
#include <vector>

#include "anim/skinning.h"
#include "geom/mesh.h"

namespace dr {

// Merges the vertices of `mesh` that agree in position (in every one of `shapes` when given,
// else in `mesh.rest`) and, when `weights` is not empty, in joints and weights; renumbers the
// triangles and compacts `mesh.rest`, `weights` and every shape alike.
void weld_vertices(TriangleMesh& mesh, std::vector<anim::VertexWeights>& weights,
                   std::vector<std::vector<glm::vec3>>* shapes = nullptr);

}  // namespace dr
