#pragma once
// A triangle mesh as flat arrays. A triangle's id is its index in `indices`; loaders keep file
// order, so ids match what other tools report for the same file.
#include <cstdint>
#include <glm/glm.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "geom/aabb.h"

namespace dr {

// A user-facing error: `what()` is one line that names the file or field and what is wrong.
struct InputError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// Output that could not be written although its directory checked out: a full disk, an I/O
// error. Also one line naming the file; main exits with its own status so scripts can retry.
struct OutputError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

struct TriangleMesh {
    std::vector<glm::uvec3> indices;
    std::vector<glm::vec3> rest;     // the pose the mesh was loaded or generated in
    std::vector<glm::vec3> current;  // what deformers write each frame; traced and refit

    size_t triangle_count() const { return indices.size(); }
    size_t vertex_count() const { return rest.size(); }
    Aabb triangle_bounds(uint32_t tri) const {
        const glm::uvec3 t = indices[tri];
        return triangle_box(current[t.x], current[t.y], current[t.z]);
    }
    Aabb bounds() const;
    // Same index triples (and so the same triangle ids): a tree built on one refits to the other.
    bool same_topology(const TriangleMesh& o) const {
        return indices == o.indices && rest.size() == o.rest.size();
    }
};

// Throws InputError naming `source` if an index is out of range or a coordinate is not finite.
void check_mesh(const TriangleMesh& mesh, const std::string& source);

// A box of full extents (sx, sy, sz) centred at the origin: 8 vertices, 12 triangles, faces wound
// counter-clockwise seen from outside.
TriangleMesh make_box(float sx, float sy, float sz);
// A unit-radius icosphere: 20 * 4^level triangles, welded.
TriangleMesh make_icosphere(int level);
// A torus around the y axis with 2 * nu * nv triangles, welded; any size from 8 triangles up.
TriangleMesh make_torus(float major_radius, float minor_radius, uint32_t nu, uint32_t nv);
// A flat sheet in the xy plane, centred on the origin, of sx by sy with nu by nv cells, two
// triangles each, welded: a flag or a piece of cloth.
TriangleMesh make_plane(float sx, float sy, uint32_t nu, uint32_t nv);
// `count` independent random triangles (unwelded) in the unit cube, of edge up to `size`.
TriangleMesh make_triangle_soup(uint32_t count, float size, uint32_t seed);

}  // namespace dr
