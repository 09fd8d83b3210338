#pragma once
// Deformers: pure functions of (rest positions, t) -> positions, so that any frame can be
// computed alone. A mesh's deformers run in the order of its `deform` list, each reading the
// previous one's output.
#include <glm/glm.hpp>
#include <memory>
#include <span>
#include <string>
#include <vector>

namespace dr::anim {

// The rest pose a deformer may take its reference lengths from (bounds, centre).
struct RestInfo {
    glm::vec3 min, max;
};

class Deformer {
  public:
    virtual ~Deformer() = default;
    // Moves every point of `points` (in place) for time t in seconds. Must not depend on
    // anything but its parameters, the point, the rest info and t.
    virtual void apply(std::span<glm::vec3> points, const RestInfo& rest, float t) const = 0;
};

using DeformerList = std::vector<std::unique_ptr<Deformer>>;

RestInfo measure_rest(std::span<const glm::vec3> rest_positions);

// out = rest, then every deformer in order; parallel over vertices.
void deform(std::span<const glm::vec3> rest_positions, const RestInfo& info,
            const DeformerList& deformers, float t, std::span<glm::vec3> out);

// Axis names in parameters: "x" | "y" | "z" -> 0 | 1 | 2; anything else is -1.
int axis_index(const std::string& name);

// A travelling sine: p[displace] += amplitude * sin(2*pi*(p[along] - speed*t) / wavelength).
struct WaveParams {
    float amplitude = 0.05f;  // length units
    float wavelength = 0.5f;  // length units
    float speed = 1.f;        // length units per second (the phase velocity)
    int along = 0;            // axis the wave travels along
    int displace = 1;         // axis the points move along
};
std::unique_ptr<Deformer> make_wave(const WaveParams& p);

// Rotation about `axis` through the rest centre, by rate * (h - centre) * sin(2*pi*frequency*t)
// radians, where h is the point's coordinate along the axis; frequency 0 holds a static twist.
struct TwistParams {
    float rate = 1.f;        // radians per length unit
    float frequency = 0.5f;  // Hz
    int axis = 1;
};
std::unique_ptr<Deformer> make_twist(const TwistParams& p);

}  // namespace dr::anim
