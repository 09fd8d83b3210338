#include "anim/morph.h"

#include <algorithm>

namespace dr::anim {

namespace {

class MorphDeformer final : public Deformer {
  public:
    MorphDeformer(std::shared_ptr<const Morph> morph, std::shared_ptr<const Skin> skin, int clip,
                  const Playback& playback, std::vector<glm::vec3> rest)
        : morph_(std::move(morph)),
          skin_(std::move(skin)),
          clip_(clip),
          playback_(playback),
          rest_(std::move(rest)) {}

    void apply(std::span<glm::vec3> points, const RestInfo&, float t) const override {
        const MorphClip& mc = morph_->clips[size_t(clip_)];
        float duration = mc.duration;
        if (skin_) duration = std::max(duration, skin_->clips[size_t(clip_)].duration);
        const float ct = playback_.clip_time(t, duration);
        apply_morph(*morph_, morph_weights(*morph_, mc, ct), rest_, points);
        if (skin_) skin_points(points, ct);
    }

  private:
    void skin_points(std::span<glm::vec3> points, float clip_time) const {
        const std::vector<glm::mat4> m = pose(*skin_, skin_->clips[size_t(clip_)], clip_time);
        parallel_for_index(points.size(), [&](size_t b, size_t e) {
            for (size_t i = b; i < e; ++i) {
                const VertexWeights& w = skin_->weights[i];
                const glm::mat4 blend = w.weight.x * m[w.joint.x] + w.weight.y * m[w.joint.y] +
                                        w.weight.z * m[w.joint.z] + w.weight.w * m[w.joint.w];
                points[i] = glm::vec3(blend * glm::vec4(points[i], 1.f));
            }
        });
    }

    std::shared_ptr<const Morph> morph_;
    std::shared_ptr<const Skin> skin_;
    int clip_;
    Playback playback_;
    std::vector<glm::vec3> rest_;
};

}  // namespace

std::vector<float> morph_weights(const Morph& morph, const MorphClip& clip, float clip_time) {
    std::vector<float> w = morph.default_weights;
    for (const WeightTrack& track : clip.tracks) {
        if (track.weights.empty()) continue;
        const std::vector<float> v = track.weights.at(clip_time);
        for (size_t j = 0; j < track.targets.size() && j < v.size(); ++j)
            w[track.targets[j]] = v[j];
    }
    return w;
}

void apply_morph(const Morph& morph, const std::vector<float>& weights,
                 std::span<const glm::vec3> rest, std::span<glm::vec3> out) {
    std::copy(rest.begin(), rest.end(), out.begin());
    // Target by target, in order: each vertex sums its offsets in the same order on any thread
    // count, since a target's entries are distinct vertices.
    for (size_t i = 0; i < morph.targets.size(); ++i) {
        const float w = weights[i];
        if (w == 0.f) continue;
        const MorphTarget& target = morph.targets[i];
        parallel_for_index(target.vertices.size(), [&](size_t b, size_t e) {
            for (size_t k = b; k < e; ++k) out[target.vertices[k]] += w * target.offsets[k];
        });
    }
}

std::unique_ptr<Deformer> make_morph(std::shared_ptr<const Morph> morph, int clip,
                                     const Playback& playback,
                                     std::vector<glm::vec3> rest_positions) {
    return std::make_unique<MorphDeformer>(std::move(morph), nullptr, clip, playback,
                                           std::move(rest_positions));
}

std::unique_ptr<Deformer> make_morph_skinning(std::shared_ptr<const Morph> morph,
                                              std::shared_ptr<const Skin> skin, int clip,
                                              const Playback& playback,
                                              std::vector<glm::vec3> rest_positions) {
    return std::make_unique<MorphDeformer>(std::move(morph), std::move(skin), clip, playback,
                                           std::move(rest_positions));
}

}  // namespace dr::anim
