#pragma once
// Deforming-mesh workloads of the Embree comparison: a mesh in its rest pose and a pose
// per frame, a pure function of the frame number. Only the benchmark uses them.
#include <functional>
#include <string>
#include <vector>

#include "geom/mesh.h"

namespace dr::bench {

struct Workload {
    std::string name;         // w1 | explode | twist | explode-1m | twist-1m
    std::string description;  // one line: source mesh, subdivision, motion
    TriangleMesh mesh;        // current has one extra, unused vertex (see make_workload)
    Aabb rest_box;            // bounds of the rest pose
    float diag = 0;           // rest_box's diagonal
    // Writes mesh.current[0, vertex_count()) for frame f of `frames` from the rest pose.
    std::function<void(TriangleMesh& mesh, int f, int frames)> deform;

    void pose(int f, int frames) { deform(mesh, f, frames); }
};

const std::vector<std::string>& workload_names();

// `subdiv` < 0 picks the workload's default number of Loop steps (w1: 2, exactly as specified;
// explode and twist: 1; explode-1m and twist-1m: those that bring the mesh nearest a million
// triangles).
// mesh.current gets vertex_count() + 1 entries: Embree reads vertex buffers 16 bytes at a time,
// so a buffer shared with it needs 4 readable bytes past the last vertex; no triangle uses the
// extra vertex. Throws InputError naming the workload or the mesh file.
Workload make_workload(const std::string& name, const std::string& mesh_path, int subdiv);

}  // namespace dr::bench
