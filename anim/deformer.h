#pragma once
// Deformers: pure functions of (rest positions, per-vertex data, t) -> positions, so that any
// frame can be computed alone, in any order, on any machine. A mesh's deformers run in the order
// of its `deform` list, each moving the previous one's output in place. Per-vertex data (skin
// weights, triangle membership) is fixed when a deformer is made, from the rest mesh.
#include <functional>
#include <glm/glm.hpp>
#include <memory>
#include <span>
#include <string>
#include <vector>

namespace dr::anim {

// The rest pose's bounds: where deformers take reference lengths and centres from.
struct RestInfo {
    glm::vec3 min{0}, max{0};
    glm::vec3 center() const { return 0.5f * (min + max); }
    glm::vec3 extent() const { return max - min; }
};

class Deformer {
  public:
    virtual ~Deformer() = default;
    // Moves `points` in place to time t (seconds). Depends on nothing but the deformer's
    // parameters and per-vertex data, the points, the rest info and t.
    virtual void apply(std::span<glm::vec3> points, const RestInfo& rest, float t) const = 0;
};

using DeformerList = std::vector<std::unique_ptr<Deformer>>;

RestInfo measure_rest(std::span<const glm::vec3> rest_positions);

// out = rest, then every deformer in order.
void deform(std::span<const glm::vec3> rest_positions, const RestInfo& info,
            const DeformerList& deformers, float t, std::span<glm::vec3> out);

// Axis names in parameters: "x" | "y" | "z" -> 0 | 1 | 2; anything else is -1.
int axis_index(const std::string& name);

// Runs `inner`, then maps every point through `m` (e.g. recorded animation in its file's units,
// then the fit that sized the rest pose).
std::unique_ptr<Deformer> then_transform(std::unique_ptr<Deformer> inner, const glm::mat4& m);

// Runs f(i) for every i in [0, n) in parallel chunks.
void parallel_for_index(size_t n, const std::function<void(size_t, size_t)>& chunk);

}  // namespace dr::anim
