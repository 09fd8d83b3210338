#include "anim/motion.h"

#include <utility>

namespace dr::anim {

namespace {

class TrsMotion final : public TransformMotion {
  public:
    TrsMotion(Keys<glm::vec3> t, RotationKeys r, Keys<glm::vec3> s)
        : t_(std::move(t)), r_(std::move(r)), s_(std::move(s)) {}
    glm::mat4 at(float t) const override {
        const glm::vec3 tr = t_.empty() ? glm::vec3(0) : t_.at(t);
        const glm::quat ro = r_.empty() ? glm::quat(1, 0, 0, 0) : r_.at(t);
        const glm::vec3 sc = s_.empty() ? glm::vec3(1) : s_.at(t);
        return trs_matrix(tr, ro, sc);
    }

  private:
    Keys<glm::vec3> t_;
    RotationKeys r_;
    Keys<glm::vec3> s_;
};

class SpinMotion final : public TransformMotion {
  public:
    SpinMotion(glm::vec3 axis, float rate, glm::vec3 center, float phase)
        : axis_(glm::normalize(axis)), rate_(rate), center_(center), phase_(phase) {}
    glm::mat4 at(float t) const override {
        const glm::quat q = glm::angleAxis(rate_ * t + phase_, axis_);
        const glm::mat3 r = glm::mat3_cast(q);
        glm::mat4 m(r);
        m[3] = glm::vec4(center_ - r * center_, 1.f);
        return m;
    }

  private:
    glm::vec3 axis_;
    float rate_;
    glm::vec3 center_;
    float phase_;
};

class ProductMotion final : public TransformMotion {
  public:
    ProductMotion(std::shared_ptr<const TransformMotion> a,
                  std::shared_ptr<const TransformMotion> b)
        : a_(std::move(a)), b_(std::move(b)) {}
    glm::mat4 at(float t) const override { return a_->at(t) * b_->at(t); }

  private:
    std::shared_ptr<const TransformMotion> a_, b_;
};

}  // namespace

glm::mat4 trs_matrix(const glm::vec3& translate, const glm::quat& rotate, const glm::vec3& scale) {
    const glm::mat3 r = glm::mat3_cast(rotate);
    glm::mat4 m(1.f);
    for (int c = 0; c < 3; ++c) m[c] = glm::vec4(r[c] * scale[c], 0.f);
    m[3] = glm::vec4(translate, 1.f);
    return m;
}

std::shared_ptr<const TransformMotion> make_trs_motion(Keys<glm::vec3> translate,
                                                       RotationKeys rotate, Keys<glm::vec3> scale) {
    return std::make_shared<TrsMotion>(std::move(translate), std::move(rotate), std::move(scale));
}

std::shared_ptr<const TransformMotion> make_spin_motion(glm::vec3 axis, float rate,
                                                        glm::vec3 center, float phase) {
    return std::make_shared<SpinMotion>(axis, rate, center, phase);
}

std::shared_ptr<const TransformMotion> make_product_motion(
    std::shared_ptr<const TransformMotion> first, std::shared_ptr<const TransformMotion> second) {
    return std::make_shared<ProductMotion>(std::move(first), std::move(second));
}

}  // namespace dr::anim
