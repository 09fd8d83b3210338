#include "scene/frames_ahead.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "base/huge_pages.h"
#include "scene/scene.h"

namespace dr {

namespace {

void fill_boxes(std::span<const glm::uvec3> indices, std::span<const glm::vec3> p,
                std::vector<Aabb>& out) {
    resize_on_huge_pages(out, indices.size());
    tbb::parallel_for(tbb::blocked_range<size_t>(0, indices.size(), 4096),
                      [&](const tbb::blocked_range<size_t>& r) {
                          for (size_t i = r.begin(); i < r.end(); ++i) {
                              const glm::uvec3 t = indices[i];
                              out[i] = triangle_box(p[t.x], p[t.y], p[t.z]);
                          }
                      });
}

}  // namespace

FramesAhead::FramesAhead(int64_t first_frame, int64_t last_frame,
                         std::function<float(int64_t)> time_of)
    : first_(first_frame), last_(last_frame), time_of_(std::move(time_of)) {}

// As the frame update moves a mesh: the sequence's rest pose of that frame, then the deformers.
bool FramesAhead::deform_to(const MeshObject& obj, int64_t frame) {
    std::span<const glm::vec3> rest = obj.mesh.rest;
    anim::RestInfo info = obj.rest_info;
    if (obj.frame_source) {
        frame_mesh_ = obj.frame_source(int(frame));
        if (!frame_mesh_.same_topology(obj.mesh)) return false;
        rest = frame_mesh_.rest;
        info = anim::measure_rest(rest);
    }
    positions_.resize(rest.size());
    anim::deform(rest, info, obj.deformers, time_of_(frame), positions_);
    return true;
}

std::span<const std::span<const Aabb>> FramesAhead::boxes(const MeshObject& obj, int64_t current,
                                                          std::span<const int64_t> frames) {
    if (boxes_.size() < frames.size()) boxes_.resize(frames.size());
    spans_.clear();
    for (size_t s = 0; s < frames.size(); ++s) {
        if (frames[s] == current) {
            fill_boxes(obj.mesh.indices, obj.mesh.current, boxes_[s]);
        } else {
            if (!deform_to(obj, frames[s])) break;
            fill_boxes(obj.mesh.indices, positions_, boxes_[s]);
        }
        spans_.push_back(boxes_[s]);
    }
    return spans_;
}

}  // namespace dr
