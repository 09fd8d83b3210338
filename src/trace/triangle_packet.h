#pragma once
// Eight triangles as rows of lanes, the layout a trace tree's leaves keep their triangles in, so
// that a leaf is one or two runs of memory tested several triangles at a time (trace/kernel/).
// The kernels' packet test is a filter in front of intersect_triangle, never a second definition
// of a hit (trace/kernel/triangle_filter.h).
#include <cstdint>
#include <glm/glm.hpp>

namespace dr {

inline constexpr int kPacketLanes = 8;

struct alignas(32) TrianglePacket {
    float p[3][3][kPacketLanes];  // [vertex][axis][lane]
    uint32_t prim[kPacketLanes];  // the triangles' ids; lanes past a leaf's end are unused

    glm::vec3 vertex(int v, int lane) const {
        return {p[v][0][lane], p[v][1][lane], p[v][2][lane]};
    }
    // cross(p1 - p0, p2 - p0) of the lane's triangle, unnormalised: from the mesh's vertices
    // gathered here, so bit for bit what the mesh itself gives.
    glm::vec3 geometric_normal(int lane) const {
        const glm::vec3 p0 = vertex(0, lane);
        return glm::cross(vertex(1, lane) - p0, vertex(2, lane) - p0);
    }
    void set(int lane, uint32_t id, const glm::vec3& p0, const glm::vec3& p1, const glm::vec3& p2) {
        const glm::vec3* v[3] = {&p0, &p1, &p2};
        for (int k = 0; k < 3; ++k)
            for (int a = 0; a < 3; ++a) p[k][a][lane] = (*v[k])[a];
        prim[lane] = id;
    }
};

// Packets a leaf of `count` triangles takes.
inline uint32_t packets_for(uint32_t count) {
    return (count + kPacketLanes - 1) / kPacketLanes;
}

}  // namespace dr
