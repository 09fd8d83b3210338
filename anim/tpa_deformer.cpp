#include "anim/tpa_deformer.h"

#include <algorithm>
#include <stdexcept>

namespace dr::anim {

void TriangleKeys::add(std::span<const float> t, std::span<const std::array<glm::vec3, 3>> c) {
    if (t.empty() || t.size() != c.size() || !std::is_sorted(t.begin(), t.end()))
        throw std::invalid_argument("TriangleKeys::add: times and corners do not match");
    times.insert(times.end(), t.begin(), t.end());
    for (const auto& k : c) corners.insert(corners.end(), k.begin(), k.end());
    first_key.push_back(uint32_t(times.size()));
}

std::array<glm::vec3, 3> TriangleKeys::at(size_t tri, float t) const {
    const uint32_t b = first_key[tri], e = first_key[tri + 1];
    const float* first = times.data() + b;
    // The first key later than t: keys before it hold up to t, so equal times resolve to the
    // later key and the segment below never has zero length.
    const uint32_t j = uint32_t(std::upper_bound(first, times.data() + e, t) - times.data());
    const auto key = [&](uint32_t k) {
        return std::array<glm::vec3, 3>{corners[3 * k], corners[3 * k + 1], corners[3 * k + 2]};
    };
    if (j == b) return key(b);
    if (j == e) return key(e - 1);
    const float u = (t - times[j - 1]) / (times[j] - times[j - 1]);
    std::array<glm::vec3, 3> out;
    for (int c = 0; c < 3; ++c)
        out[c] = corners[3 * (j - 1) + c] + u * (corners[3 * j + c] - corners[3 * (j - 1) + c]);
    return out;
}

namespace {

class TpaDeformer final : public Deformer {
  public:
    explicit TpaDeformer(TriangleKeys keys) : keys_(std::move(keys)) {}
    void apply(std::span<glm::vec3> points, const RestInfo&, float t) const override {
        const size_t n = std::min(keys_.triangle_count(), points.size() / 3);
        parallel_for_index(n, [&](size_t b, size_t e) {
            for (size_t i = b; i < e; ++i) {
                const std::array<glm::vec3, 3> c = keys_.at(i, t);
                for (int k = 0; k < 3; ++k) points[3 * i + k] = c[k];
            }
        });
    }

  private:
    TriangleKeys keys_;
};

}  // namespace

std::unique_ptr<Deformer> make_tpa_deformer(TriangleKeys keys) {
    return std::make_unique<TpaDeformer>(std::move(keys));
}

}  // namespace dr::anim
