#pragma once
// Procedural deformers. Each documents its parameters with units and defaults; every one is the
// identity when its amplitude (amount, angle, rate, speed) is zero.
#include <cstdint>
#include <memory>

#include "anim/deformer.h"
#include "geom/mesh.h"

namespace dr::anim {

// A travelling sine: p[displace] += amplitude * sin(2*pi*(p[along] - speed*t) / wavelength).
struct WaveParams {
    float amplitude = 0.05f;  // length
    float wavelength = 0.5f;  // length, > 0
    float speed = 1.f;        // length per second (phase velocity)
    int along = 0;            // axis the wave travels along
    int displace = 1;         // axis the points move along
};
std::unique_ptr<Deformer> make_wave(const WaveParams& p);

// Rotation about `axis` through the rest centre, by rate * (h - centre) * s(t) radians, h the
// point's coordinate along the axis and s(t) = sin(2*pi*frequency*t), or 1 when frequency is 0.
struct TwistParams {
    float rate = 1.f;        // radians per length
    float frequency = 0.5f;  // Hz
    int axis = 1;
};
std::unique_ptr<Deformer> make_twist(const TwistParams& p);

// Bends the `along` axis into a circular arc towards `toward`, the whole rest length turning by
// angle * s(t) radians (s as for twist); the rest centre stays put.
struct BendParams {
    float angle = 1.f;       // radians over the rest extent
    float frequency = 0.5f;  // Hz
    int along = 1;
    int toward = 0;
};
std::unique_ptr<Deformer> make_bend(const BendParams& p);

// Scales the cross-section perpendicular to `axis` by 1 + amount * (h - centre) / extent * s(t):
// one end swells while the other thins.
struct TaperParams {
    float amount = 0.5f;     // relative scale change across the rest extent
    float frequency = 0.5f;  // Hz
    int axis = 1;
};
std::unique_ptr<Deformer> make_taper(const TaperParams& p);

// Uniform scale about the rest centre by 1 + amount * sin(2*pi*frequency*t): a heartbeat.
struct PulseParams {
    float amount = 0.1f;    // relative
    float frequency = 1.f;  // Hz
};
std::unique_ptr<Deformer> make_pulse(const PulseParams& p);

// A smooth, time-varying displacement: each coordinate moves by amplitude * simplex noise of
// (p * frequency, t * speed) (GLM's 4D simplex noise), like a flag or cloth in the wind.
struct NoiseParams {
    float amplitude = 0.02f;  // length
    float frequency = 4.f;    // features per length
    float speed = 1.f;        // noise-space units per second
};
std::unique_ptr<Deformer> make_noise(const NoiseParams& p);

// Every triangle flies along its normal and spins about its centroid, from time `start` on; a
// seeded hash varies speed and spin axis per triangle. The mesh must be unwelded (no vertex shared
// by two triangles) so that triangles can separate; see unweld().
struct ExplodeParams {
    float speed = 0.5f;   // length per second along the normal (varied by 0.5..1.5 per triangle)
    float spin = 3.f;     // radians per second
    float start = 0.f;    // seconds
    float gravity = 0.f;  // length per second squared, along -y
    uint32_t seed = 1;
};
std::unique_ptr<Deformer> make_explode(const ExplodeParams& p, const TriangleMesh& mesh);

// A copy with three vertices of its own per triangle (same triangle ids).
TriangleMesh unweld(const TriangleMesh& mesh);

}  // namespace dr::anim
