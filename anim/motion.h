#pragma once
// A local transform over time, for instances, transform groups and camera rigs.
#include <glm/glm.hpp>
#include <memory>

#include "anim/curve.h"

namespace dr::anim {

class TransformMotion {
  public:
    virtual ~TransformMotion() = default;
    virtual glm::mat4 at(float t) const = 0;
};

// translate(t) * rotate(t) * scale(t); a part whose keys are empty is the identity.
std::shared_ptr<const TransformMotion> make_trs_motion(Keys<glm::vec3> translate,
                                                       RotationKeys rotate, Keys<glm::vec3> scale);

// A rotation by rate * t + phase radians about `axis` (need not be unit, not zero) through
// `center`.
std::shared_ptr<const TransformMotion> make_spin_motion(glm::vec3 axis, float rate,
                                                        glm::vec3 center, float phase = 0.f);

// first->at(t) * second->at(t): second is applied first.
std::shared_ptr<const TransformMotion> make_product_motion(
    std::shared_ptr<const TransformMotion> first, std::shared_ptr<const TransformMotion> second);

// The matrix translate * rotate * scale.
glm::mat4 trs_matrix(const glm::vec3& translate, const glm::quat& rotate, const glm::vec3& scale);

}  // namespace dr::anim
