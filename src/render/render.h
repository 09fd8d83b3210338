#pragma once
// Renders one frame: tiles in parallel, a primary ray per sample, the closest hit, one shadow
// ray per light, Lambert shading plus an ambient term. Pixels depend only on the scene and the
// frame number: samples are seeded from (pixel, frame, sample index), never from the thread.
#include <cstdint>
#include <vector>

#include "geom/ray.h"
#include "scene/frame_update.h"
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
    // Box and triangle tests inside each mesh's trace tree, by mesh id, of all rays: each mesh
    // tree's part of work(), for the auto policy's shares (the top tree's is the rest).
    std::vector<uint64_t> mesh_work;
    uint64_t rays() const { return primary_rays + shadow_rays; }
    FrameWork frame_work() const { return {rays(), work(), mesh_work}; }
    // Box and triangle tests of all rays: the traversal work.
    uint64_t work() const {
        return primary.box_tests + primary.tri_tests + shadow.box_tests + shadow.tri_tests;
    }
    RenderCounters& operator+=(const RenderCounters& o);
};

// With `cost`, also fills one value per pixel: box plus triangle tests of the pixel's primary and
// shadow rays, averaged over its samples.
Image render_frame(const Scene& scene, const RenderSettings& settings, RenderCounters& counters,
                   std::vector<float>* cost = nullptr);

// The cost AOV as a false-colour image on a fixed scale: 0 tests per pixel is dark blue, then
// cyan, green and yellow, and kCostScale or more is red (linear in between).
inline constexpr float kCostScale = 400.f;
Image cost_heat_map(const std::vector<float>& cost, int width, int height);

// Sample k of n within a pixel, in [0, 1)^2: an n-cell stratified grid with a jitter hashed from
// (x, y, frame, k). Exposed for tests.
glm::vec2 sample_offset(uint32_t x, uint32_t y, uint32_t frame, uint32_t k, uint32_t n);

// The time of sample k of n within the shutter, in [0, 1): one sample in each of n equal strata,
// the strata dealt to the samples in an order shuffled per (x, y, frame) so that a sample's time
// does not follow its cell of sample_offset's grid, with a jitter hashed from (x, y, frame, k).
// Exposed for tests.
float sample_time(uint32_t x, uint32_t y, uint32_t frame, uint32_t k, uint32_t n);

}  // namespace dr
