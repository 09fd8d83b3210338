#pragma once
// A pinhole camera: the seed's vertical field of view in degrees, an aspect ratio and LookAt.
#include <cmath>
#include <glm/glm.hpp>

#include "geom/ray.h"

namespace dr {

struct CameraSpec {
    float fov_degrees = 40.f;  // vertical
    float aspect = 0.f;        // width / height of the image plane; 0 = the image's own
    glm::vec3 from{0, 0, 5}, at{0, 0, 0}, up{0, 1, 0};
};

class Camera {
  public:
    Camera(const CameraSpec& spec, int width, int height)
        : origin_(spec.from), width_(float(width)), height_(float(height)) {
        const float aspect = spec.aspect > 0.f ? spec.aspect : float(width) / float(height);
        const float half_h = std::tan(glm::radians(spec.fov_degrees) * 0.5f);
        forward_ = glm::normalize(spec.at - spec.from);
        right_ = glm::normalize(glm::cross(forward_, spec.up)) * (half_h * aspect);
        up_ = glm::normalize(glm::cross(right_, forward_)) * half_h;
    }
    // A ray through image position (x, y) in pixels, (0, 0) the top-left corner.
    Ray ray(float x, float y) const {
        const float sx = 2.f * x / width_ - 1.f, sy = 1.f - 2.f * y / height_;
        Ray r;
        r.origin = origin_;
        r.dir = glm::normalize(forward_ + sx * right_ + sy * up_);
        return r;
    }

  private:
    glm::vec3 origin_, forward_, right_, up_;
    float width_, height_;
};

}  // namespace dr
