#include "anim/deformer.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <limits>

namespace dr::anim {

RestInfo measure_rest(std::span<const glm::vec3> rest_positions) {
    if (rest_positions.empty()) return {};
    RestInfo info{glm::vec3(std::numeric_limits<float>::infinity()),
                  glm::vec3(-std::numeric_limits<float>::infinity())};
    for (const glm::vec3& p : rest_positions) {
        info.min = glm::min(info.min, p);
        info.max = glm::max(info.max, p);
    }
    return info;
}

void deform(std::span<const glm::vec3> rest_positions, const RestInfo& info,
            const DeformerList& deformers, float t, std::span<glm::vec3> out) {
    std::copy(rest_positions.begin(), rest_positions.end(), out.begin());
    for (const auto& d : deformers) d->apply(out, info, t);
}

int axis_index(const std::string& name) {
    if (name == "x") return 0;
    if (name == "y") return 1;
    if (name == "z") return 2;
    return -1;
}

namespace {

class ThenTransform final : public Deformer {
  public:
    ThenTransform(std::unique_ptr<Deformer> inner, const glm::mat4& m)
        : inner_(std::move(inner)), m_(m) {}
    void apply(std::span<glm::vec3> points, const RestInfo& rest, float t) const override {
        inner_->apply(points, rest, t);
        parallel_for_index(points.size(), [&](size_t b, size_t e) {
            for (size_t i = b; i < e; ++i) points[i] = glm::vec3(m_ * glm::vec4(points[i], 1.f));
        });
    }

  private:
    std::unique_ptr<Deformer> inner_;
    glm::mat4 m_;
};

}  // namespace

std::unique_ptr<Deformer> then_transform(std::unique_ptr<Deformer> inner, const glm::mat4& m) {
    if (m == glm::mat4(1)) return inner;
    return std::make_unique<ThenTransform>(std::move(inner), m);
}

void parallel_for_index(size_t n, const std::function<void(size_t, size_t)>& chunk) {
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 2048),
                      [&](const tbb::blocked_range<size_t>& r) { chunk(r.begin(), r.end()); });
}

}  // namespace dr::anim
