#pragma once
// The frames ahead of the one being rendered. Deformers are pure functions of time and mesh
// sequences are files on disk, so a mesh's triangles at any later frame are known now: what a
// tree built for the frames ahead (bvh/build_temporal.h) is built over.
#include <cstdint>
#include <functional>
#include <span>
#include <vector>

#include "geom/aabb.h"
#include "geom/mesh.h"

namespace dr {

struct MeshObject;

class FramesAhead {
  public:
    // Frames run first_frame .. last_frame; time_of gives a frame's time in seconds (the
    // sequence's SequenceSettings::time_of, so that a sample's positions are the same floats the
    // frame itself computes).
    FramesAhead(int64_t first_frame, int64_t last_frame, std::function<float(int64_t)> time_of);

    int64_t first_frame() const { return first_; }
    int64_t last_frame() const { return last_; }
    // The last frame this process renders (FutureBoxes::render_end); negative: not known.
    int64_t render_end = -1;

    // The canonical triangle boxes of `obj` at each of `frames`, in order. A frame equal to
    // `current` reads the mesh's current positions instead of deforming again. The samples stop
    // before the first frame of a mesh sequence whose topology is not the current mesh's: a tree
    // over these triangles cannot be refit to it. The spans stay valid until the next call.
    std::span<const std::span<const Aabb>> boxes(const MeshObject& obj, int64_t current,
                                                 std::span<const int64_t> frames);

  private:
    // Positions of `obj` at `frame` into positions_; false for another topology.
    bool deform_to(const MeshObject& obj, int64_t frame);

    int64_t first_, last_;
    std::function<float(int64_t)> time_of_;
    std::vector<std::vector<Aabb>> boxes_;  // one buffer per sample, kept between calls
    std::vector<std::span<const Aabb>> spans_;
    std::vector<glm::vec3> positions_;
    TriangleMesh frame_mesh_;
};

}  // namespace dr
