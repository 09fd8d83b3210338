#pragma once
// Shape keys (morph targets): positions = base + sum_i w_i(t) * (target_i - base), with each
// target's weight keyed over time. Where a mesh is also skinned, the morph comes first and the
// skin moves the morphed positions (glTF's order).
#include <glm/glm.hpp>
#include <memory>
#include <string>
#include <vector>

#include "anim/curve.h"
#include "anim/deformer.h"
#include "anim/playback.h"
#include "anim/skinning.h"

namespace dr::anim {

// One target as its displacement from the base, kept only where it moves a vertex.
struct MorphTarget {
    std::vector<uint32_t> vertices;  // ascending
    std::vector<glm::vec3> offsets;  // target - base, one per entry of `vertices`
};

// Keyed weights of some targets (those of one mesh of the file), in one clip: every key's value
// holds one weight per entry of `targets`.
struct WeightTrack {
    std::vector<uint32_t> targets;  // indices into Morph::targets
    Keys<std::vector<float>> weights;
};

struct MorphClip {
    std::string name;
    float duration = 0.f;  // clip seconds
    std::vector<WeightTrack> tracks;
};

struct Morph {
    std::vector<MorphTarget> targets;
    std::vector<float> default_weights;  // one per target: its weight where no track keys it
    std::vector<MorphClip> clips;
};

// Every target's weight at a clip time: default weights, overwritten by the clip's tracks.
std::vector<float> morph_weights(const Morph& morph, const MorphClip& clip, float clip_time);

// positions = rest + sum_i weights[i] * offsets_i.
void apply_morph(const Morph& morph, const std::vector<float>& weights,
                 std::span<const glm::vec3> rest, std::span<glm::vec3> out);

// The morph deformer: replaces positions with the morphed rest pose at the playback's clip time.
std::unique_ptr<Deformer> make_morph(std::shared_ptr<const Morph> morph, int clip,
                                     const Playback& playback,
                                     std::vector<glm::vec3> rest_positions);

// Morph, then linear blend skinning of the morphed positions by the skin's clip of the same
// index (the same animation of the file drives both).
std::unique_ptr<Deformer> make_morph_skinning(std::shared_ptr<const Morph> morph,
                                              std::shared_ptr<const Skin> skin, int clip,
                                              const Playback& playback,
                                              std::vector<glm::vec3> rest_positions);

}  // namespace dr::anim
