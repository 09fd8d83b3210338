#include "bvh/mesh_bvh.h"

#include <tbb/parallel_for.h>

#include "base/huge_pages.h"

namespace dr {

void fill_triangle_boxes(const TriangleMesh& mesh, std::vector<Aabb>& boxes) {
    resize_on_huge_pages(boxes, mesh.triangle_count());
    tbb::parallel_for(size_t(0), boxes.size(),
                      [&](size_t i) { boxes[i] = mesh.triangle_bounds(uint32_t(i)); });
}

void rebuild_mesh_tree(Bvh& bvh, MeshTraceTree& trace, const TriangleMesh& mesh,
                       const BuildOptions& options, BuildWorkspace& workspace) {
    check_build_options(options);
    lend_packet_memory(trace, workspace);
    rebuild_bvh(bvh, mesh, options, workspace);
    remake_trace_tree(trace, bvh, mesh);
}

std::vector<Aabb> triangle_boxes(const TriangleMesh& mesh) {
    std::vector<Aabb> boxes;
    fill_triangle_boxes(mesh, boxes);
    return boxes;
}

}  // namespace dr
