#include "anim/keyframes.h"

namespace dr::anim {

namespace {

class Keyframes final : public Deformer {
  public:
    Keyframes(std::shared_ptr<const KeyframeTrack> track, const Playback& playback)
        : track_(std::move(track)), playback_(playback) {}

    void apply(std::span<glm::vec3> points, const RestInfo&, float t) const override {
        const KeyframeTrack& k = *track_;
        const KeySpan s = find_span(k.times, playback_.clip_time(t, k.duration()));
        const std::vector<glm::vec3>& a = k.shapes[s.i];
        if (s.w == 0.f) {
            std::copy(a.begin(), a.end(), points.begin());
            return;
        }
        const std::vector<glm::vec3>& b = k.shapes[s.i + 1];
        parallel_for_index(points.size(), [&](size_t lo, size_t hi) {
            // a + w (b - a), not glm::mix's a (1 - w) + b w: equal shapes blend to exactly a.
            for (size_t i = lo; i < hi; ++i) points[i] = a[i] + s.w * (b[i] - a[i]);
        });
    }

  private:
    std::shared_ptr<const KeyframeTrack> track_;
    Playback playback_;
};

}  // namespace

std::unique_ptr<Deformer> make_keyframes(std::shared_ptr<const KeyframeTrack> track,
                                         const Playback& playback) {
    return std::make_unique<Keyframes>(std::move(track), playback);
}

}  // namespace dr::anim
