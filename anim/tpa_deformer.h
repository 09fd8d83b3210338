#pragma once
// BART's animated triangles (`tpa`): every triangle has its own keys, each a time and the three
// corners. Before the first key a triangle holds the first key's corners, after the last the
// last's, and between two keys its corners move linearly in time, as BART defines it. Equal key
// times make a jump: the later key holds from that time on.
#include <array>
#include <glm/glm.hpp>
#include <memory>
#include <span>
#include <vector>

#include "anim/deformer.h"

namespace dr::anim {

// Every triangle's keys, flat: triangle i's keys are [first_key[i], first_key[i + 1]).
struct TriangleKeys {
    std::vector<uint32_t> first_key{0};
    std::vector<float> times;
    std::vector<glm::vec3> corners;  // three per key

    size_t triangle_count() const { return first_key.size() - 1; }
    // Appends a triangle; `times` must not decrease and be as many as `corners`, at least one.
    void add(std::span<const float> times, std::span<const std::array<glm::vec3, 3>> corners);
    std::array<glm::vec3, 3> at(size_t tri, float t) const;
};

// Moves a mesh whose vertices are its triangles' corners (triangle i owns vertices 3i .. 3i+2)
// to the keys' corners at t; the points it is handed are replaced, not moved.
std::unique_ptr<Deformer> make_tpa_deformer(TriangleKeys keys);

}  // namespace dr::anim
