#pragma once
// Per-vertex keyframe playback: whole shapes at key times, linearly interpolated. Serves recorded
// vertex animation (MD2/MD3 characters) and morphs between shapes of one topology.
#include <glm/glm.hpp>
#include <memory>
#include <vector>

#include "anim/deformer.h"
#include "anim/playback.h"

namespace dr::anim {

struct KeyframeTrack {
    std::vector<float> times;                    // sorted, clip seconds
    std::vector<std::vector<glm::vec3>> shapes;  // one per time, all of the same vertex count
    float duration() const { return times.empty() ? 0.f : times.back(); }
};

// Replaces positions with the track's shape at the playback's clip time.
std::unique_ptr<Deformer> make_keyframes(std::shared_ptr<const KeyframeTrack> track,
                                         const Playback& playback);

}  // namespace dr::anim
