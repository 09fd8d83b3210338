#pragma once
// Deforming-mesh workloads of the Embree comparison: a mesh in its rest pose and a pose
// per frame, a pure function of the frame number. Only the benchmark uses them.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "geom/mesh.h"

namespace dr::bench {

struct Workload {
    std::string name;         // w1 | explode | twist | explode-1m | twist-1m | torus-N
    std::string description;  // one line: source mesh, subdivision, motion
    TriangleMesh mesh;        // current has one extra, unused vertex (see make_workload)
    Aabb rest_box;            // bounds of the rest pose
    float diag = 0;           // rest_box's diagonal
    // Writes mesh.current[0, vertex_count()) for frame f of `frames` from the rest pose; f may lie
    // between frames (the blur workload's shutter).
    std::function<void(TriangleMesh& mesh, float f, int frames)> deform;

    void pose(int f, int frames) { deform(mesh, float(f), frames); }
    void pose_at(float f, int frames) { deform(mesh, f, frames); }
};

const std::vector<std::string>& workload_names();

// `subdiv` < 0 picks the workload's default number of Loop steps (w1: 2, exactly as specified;
// explode and twist: 1; explode-1m and twist-1m: those that bring the mesh nearest a million
// triangles).
// mesh.current gets vertex_count() + 1 entries: Embree reads vertex buffers 16 bytes at a time,
// so a buffer shared with it needs 4 readable bytes past the last vertex; no triangle uses the
// extra vertex. Throws InputError naming the workload or the mesh file.
Workload make_workload(const std::string& name, const std::string& mesh_path, int subdiv);

// "100k", "1M", "4m", "250000" -> a triangle count. Throws InputError naming `field` and the item.
uint64_t parse_count(const std::string& item, const std::string& field);

// A procedural torus of about `triangles` triangles (the scaling benchmark's mesh).
TriangleMesh make_bench_torus(uint64_t triangles);
// A travelling wave along x lifts mesh.current in y from the rest pose; t is its phase.
void apply_wave(TriangleMesh& mesh, float t);
// make_bench_torus as a workload (current padded as make_workload pads it), posed by the wave
// with its phase running a full turn over the frames.
Workload make_torus_workload(uint64_t triangles);

}  // namespace dr::bench
