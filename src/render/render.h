#pragma once
// Renders one frame: tiles in parallel, a primary ray per sample, the closest hit, one shadow
// ray per light, Lambert shading plus an ambient term. Pixels depend only on the scene and the
// frame number: samples are seeded from (pixel, frame, sample index), never from the thread.
#include <cstdint>
#include <vector>

#include "geom/ray.h"
#include "scene/scene.h"

namespace dr {

struct RenderSettings {
    int width = 800, height = 600;
    int samples = 1;  // per pixel, stratified and jittered (one sample: the pixel centre)
    uint32_t frame = 0;
};

struct Image {
    int width = 0, height = 0;
    std::vector<float> rgb;  // linear, row-major from the top-left, 3 floats per pixel
};

struct RenderCounters {
    uint64_t primary_rays = 0, shadow_rays = 0;
    TraceCounters primary, shadow;
    uint64_t rays() const { return primary_rays + shadow_rays; }
    RenderCounters& operator+=(const RenderCounters& o);
};

Image render_frame(const Scene& scene, const RenderSettings& settings, RenderCounters& counters);

// Sample k of n within a pixel, in [0, 1)^2: an n-cell stratified grid with a jitter hashed from
// (x, y, frame, k). Exposed for tests.
glm::vec2 sample_offset(uint32_t x, uint32_t y, uint32_t frame, uint32_t k, uint32_t n);

}  // namespace dr
