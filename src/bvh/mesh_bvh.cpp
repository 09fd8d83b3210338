#include "bvh/mesh_bvh.h"

#include <tbb/parallel_for.h>

namespace dr {

void fill_triangle_boxes(const TriangleMesh& mesh, std::vector<Aabb>& boxes) {
    boxes.resize(mesh.triangle_count());
    tbb::parallel_for(size_t(0), boxes.size(),
                      [&](size_t i) { boxes[i] = mesh.triangle_bounds(uint32_t(i)); });
}

std::vector<Aabb> triangle_boxes(const TriangleMesh& mesh) {
    std::vector<Aabb> boxes;
    fill_triangle_boxes(mesh, boxes);
    return boxes;
}

}  // namespace dr
