#include "anim/deformer.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>

namespace dr::anim {

namespace {

constexpr float kTau = 2.f * std::numbers::pi_v<float>;

template <class PerPoint>
void for_each_point(std::span<glm::vec3> points, PerPoint&& f) {
    tbb::parallel_for(tbb::blocked_range<size_t>(0, points.size(), 4096),
                      [&](const tbb::blocked_range<size_t>& r) {
                          for (size_t i = r.begin(); i < r.end(); ++i) f(points[i]);
                      });
}

class Wave final : public Deformer {
  public:
    explicit Wave(const WaveParams& p) : p_(p) {}
    void apply(std::span<glm::vec3> points, const RestInfo&, float t) const override {
        if (p_.amplitude == 0.f) return;
        const float k = kTau / p_.wavelength, phase = p_.speed * t;
        for_each_point(points, [&](glm::vec3& q) {
            q[p_.displace] += p_.amplitude * std::sin(k * (q[p_.along] - phase));
        });
    }

  private:
    WaveParams p_;
};

class Twist final : public Deformer {
  public:
    explicit Twist(const TwistParams& p) : p_(p) {}
    void apply(std::span<glm::vec3> points, const RestInfo& rest, float t) const override {
        const float amount = p_.frequency == 0.f ? 1.f : std::sin(kTau * p_.frequency * t);
        const float rate = p_.rate * amount;
        if (rate == 0.f) return;
        const glm::vec3 c = 0.5f * (rest.min + rest.max);
        const int a = p_.axis, u = (a + 1) % 3, v = (a + 2) % 3;
        for_each_point(points, [&](glm::vec3& q) {
            const float angle = rate * (q[a] - c[a]);
            const float cs = std::cos(angle), sn = std::sin(angle);
            const float du = q[u] - c[u], dv = q[v] - c[v];
            q[u] = c[u] + cs * du - sn * dv;
            q[v] = c[v] + sn * du + cs * dv;
        });
    }

  private:
    TwistParams p_;
};

}  // namespace

RestInfo measure_rest(std::span<const glm::vec3> rest_positions) {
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

std::unique_ptr<Deformer> make_wave(const WaveParams& p) {
    return std::make_unique<Wave>(p);
}
std::unique_ptr<Deformer> make_twist(const TwistParams& p) {
    return std::make_unique<Twist>(p);
}

}  // namespace dr::anim
