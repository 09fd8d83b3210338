#pragma once
// Axis-aligned box on glm. An empty box has min = +inf, max = -inf so that growing it by any
// point gives that point exactly; min/max are exact, so boxes grown in any order agree bit for bit.
#include <glm/glm.hpp>
#include <limits>

namespace dr {

struct Aabb {
    glm::vec3 min{std::numeric_limits<float>::infinity()};
    glm::vec3 max{-std::numeric_limits<float>::infinity()};

    void grow(const glm::vec3& p) {
        min = glm::min(min, p);
        max = glm::max(max, p);
    }
    void grow(const Aabb& b) {
        min = glm::min(min, b.min);
        max = glm::max(max, b.max);
    }
    bool empty() const { return min.x > max.x || min.y > max.y || min.z > max.z; }
    glm::vec3 extent() const { return empty() ? glm::vec3(0) : max - min; }
    glm::vec3 center() const { return 0.5f * (min + max); }
    float area() const {
        glm::vec3 e = extent();
        return 2.f * (e.x * e.y + e.y * e.z + e.z * e.x);
    }
    float volume() const {
        glm::vec3 e = extent();
        return e.x * e.y * e.z;
    }
    int longest_axis() const {
        glm::vec3 e = extent();
        return (e.x >= e.y && e.x >= e.z) ? 0 : (e.y >= e.z ? 1 : 2);
    }
    bool contains(const Aabb& b) const {
        return glm::all(glm::lessThanEqual(min, b.min)) &&
               glm::all(glm::greaterThanEqual(max, b.max));
    }
    bool contains(const glm::vec3& p) const {
        return glm::all(glm::lessThanEqual(min, p)) && glm::all(glm::greaterThanEqual(max, p));
    }
    // -0.0 and +0.0 compare equal but differ in bits; min/max keep whichever came first. Adding
    // +0.0 maps -0.0 to +0.0, so boxes made from the same points in any order are bit-identical.
    Aabb canonical() const { return {min + 0.0f, max + 0.0f}; }
    bool operator==(const Aabb& o) const = default;
};

inline Aabb triangle_box(const glm::vec3& a, const glm::vec3& b, const glm::vec3& c) {
    Aabb box;
    box.grow(a);
    box.grow(b);
    box.grow(c);
    return box.canonical();
}

}  // namespace dr
