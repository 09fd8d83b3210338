#include "io/mesh_io.h"

#include "io/file_checks.h"
#include "io/mesh_binary.h"
#include "io/mesh_text.h"

#include <OpenMesh/Core/IO/IOManager.hh>
#include <OpenMesh/Core/IO/MeshIO.hh>
#include <OpenMesh/Core/IO/importer/ImporterT.hh>
#include <OpenMesh/Core/Mesh/PolyMesh_ArrayKernelT.hh>
#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>
#include <OpenMesh/Core/System/omstream.hh>
#include <OpenMesh/Tools/Subdivider/Uniform/LoopT.hh>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace dr {

namespace {

using PolyMesh = OpenMesh::PolyMesh_ArrayKernelT<>;

// OpenMesh's importer builds a half-edge mesh and drops faces it cannot link (non-manifold ones),
// which would renumber the triangles after them. This importer also records every face exactly
// as the reader delivers it, and refuses faces whose indices are out of range before OpenMesh
// sees them.
class FaceRecorder : public OpenMesh::IO::ImporterT<PolyMesh> {
  public:
    explicit FaceRecorder(PolyMesh& mesh) : ImporterT(mesh) {}

    OpenMesh::FaceHandle add_face(const VHandles& face) override {
        const size_t n = n_vertices();
        for (const auto& vh : face)
            if (!vh.is_valid() || size_t(vh.idx()) >= n) {
                if (bad_index < 0) bad_index = vh.idx(), bad_face = long(polygon_start.size());
                return OpenMesh::FaceHandle();
            }
        polygon_start.push_back(uint32_t(corners.size()));
        for (const auto& vh : face) corners.push_back(uint32_t(vh.idx()));
        return face.size() >= 3 ? ImporterT::add_face(face) : OpenMesh::FaceHandle();
    }

    std::vector<uint32_t> polygon_start, corners;
    long bad_index = -1, bad_face = -1;
};

void silence_openmesh() {
    static const bool once = [] {
        omerr().disable();
        omlog().disable();
        omout().disable();
        return true;
    }();
    (void)once;
}

void check_mesh_file(const std::string& path) {
    check_readable_file(path, "mesh file");
    const std::string ext = lower_extension(path);
    if (ext != ".ply" && ext != ".obj" && ext != ".off" && ext != ".stl")
        throw InputError(path + ": unsupported mesh format '" + ext +
                         "' (expected .ply, .obj, .off or .stl)");
}

}  // namespace

TriangleMesh load_mesh(const std::string& path) {
    check_mesh_file(path);
    silence_openmesh();
    PolyMesh poly;
    FaceRecorder recorder(poly);
    OpenMesh::IO::Options options;
    const std::string ext = lower_extension(path);
    if (ext == ".ply") check_ply_file(path);
    if (ext == ".stl") check_stl_file(path);
    bool read_ok;
    if (ext == ".off" || ext == ".obj") {
        // Text formats are read from the clean text of our check, never from the file itself.
        std::istringstream in(ext == ".off" ? checked_off_text(path) : checked_obj_text(path));
        read_ok = OpenMesh::IO::IOManager().read(in, ext.substr(1), recorder, options);
    } else {
        read_ok = OpenMesh::IO::IOManager().read(path, recorder, options);
    }
    if (!read_ok) throw InputError(path + ": not a readable mesh of its format");
    if (recorder.bad_index >= 0)
        throw InputError(path + ": face " + std::to_string(recorder.bad_face) +
                         " refers to vertex " + std::to_string(recorder.bad_index) +
                         ", out of range (the file has " + std::to_string(poly.n_vertices()) +
                         " vertices)");
    TriangleMesh mesh;
    mesh.rest.reserve(poly.n_vertices());
    for (const auto& vh : poly.vertices()) {
        const auto& p = poly.point(vh);
        mesh.rest.emplace_back(p[0], p[1], p[2]);
    }
    const auto& start = recorder.polygon_start;
    const auto& corners = recorder.corners;
    for (size_t f = 0; f < start.size(); ++f) {
        const size_t b = start[f], e = f + 1 < start.size() ? start[f + 1] : corners.size();
        for (size_t k = b + 1; k + 1 < e; ++k)
            mesh.indices.emplace_back(corners[b], corners[k], corners[k + 1]);
    }
    check_mesh(mesh, path);
    mesh.current = mesh.rest;
    return mesh;
}

TriangleMesh loop_subdivide(const TriangleMesh& mesh, int steps, const std::string& source) {
    if (steps <= 0) return mesh;
    silence_openmesh();
    using TriMesh = OpenMesh::TriMesh_ArrayKernelT<>;
    TriMesh tri;
    std::vector<TriMesh::VertexHandle> vh;
    vh.reserve(mesh.vertex_count());
    for (const glm::vec3& p : mesh.rest)
        vh.push_back(tri.add_vertex(TriMesh::Point(p.x, p.y, p.z)));
    for (const glm::uvec3& t : mesh.indices) tri.add_face(vh[t.x], vh[t.y], vh[t.z]);
    OpenMesh::Subdivider::Uniform::LoopT<TriMesh> loop;
    loop.attach(tri);
    loop(size_t(steps));
    loop.detach();
    TriangleMesh out;
    out.rest.reserve(tri.n_vertices());
    for (const auto& v : tri.vertices()) {
        const auto& p = tri.point(v);
        out.rest.emplace_back(p[0], p[1], p[2]);
    }
    out.indices.reserve(tri.n_faces());
    for (const auto& f : tri.faces()) {
        glm::uvec3 t;
        int k = 0;
        for (const auto& v : tri.fv_range(f)) t[k++] = uint32_t(v.idx());
        out.indices.push_back(t);
    }
    check_mesh(out, source + " (after Loop subdivision)");
    out.current = out.rest;
    return out;
}

}  // namespace dr
