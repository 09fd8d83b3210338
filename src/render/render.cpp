#include "render/render.h"

#include <tbb/blocked_range2d.h>
#include <tbb/combinable.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <span>
#include <vector>

#include "base/hash.h"
#include "geom/motion_time.h"
#include "scene/trace.h"
#include "trace/kernels.h"

namespace dr {

namespace {

// A block of pixels is traced together: kBlockW x kBlockH, as kBlockW / kQuadW quads of
// kQuadW x kBlockH pixels, each quad one packet of primary rays (kRaysPerPacket). Square-ish
// packets stay closer together through the tree than a row's eight pixels
// (docs/performance.md).
constexpr int kBlockW = 8, kBlockH = 2, kQuadW = 4;
constexpr int kTile = kBlockW * kBlockH;
static_assert(kQuadW * kBlockH == kRaysPerPacket, "a quad is one packet");

// The pixels of a block clipped to the image, quad by quad, each quad row-major: so the first
// kRaysPerPacket of them are the first quad's, as trace_scene_packet takes them.
struct BlockPixels {
    int n = 0;
    int x[kTile], y[kTile];
};

BlockPixels block_pixels(int x0, int y0, int width, int height) {
    BlockPixels b;
    const int w = std::min(kBlockW, width - x0), h = std::min(kBlockH, height - y0);
    for (int q = 0; q < w; q += kQuadW)
        for (int j = 0; j < h; ++j)
            for (int i = q; i < std::min(q + kQuadW, w); ++i) {
                b.x[b.n] = x0 + i;
                b.y[b.n++] = y0 + j;
            }
    return b;
}

struct ShadingPoint {
    glm::vec3 position, normal;
};

// Normal i of a mesh: at the frame, or for a blurred mesh between the steps around `time`, as
// its positions are (geom/motion_time.h).
glm::vec3 normal_at(const MeshObject& obj, uint32_t i, float time) {
    if (!obj.blurred()) return obj.normals[i];
    const StepTime st = step_time(time, int(obj.step_normals.size()));
    return lerp_step(obj.step_normals[size_t(st.segment)][i],
                     obj.step_normals[size_t(st.segment) + 1][i], st.f);
}

ShadingPoint shading_point(const Scene& scene, const Ray& ray, const SceneHit& hit, float time) {
    const Instance& inst = scene.instances[hit.inst];
    const MeshObject& obj = scene.meshes[inst.mesh];
    glm::vec3 n;
    if (obj.smooth) {
        const glm::uvec3 t = obj.mesh.indices[hit.prim];
        n = (1.f - hit.u - hit.v) * normal_at(obj, t.x, time) + hit.u * normal_at(obj, t.y, time) +
            hit.v * normal_at(obj, t.z, time);
    } else {
        n = normal_at(obj, hit.prim, time);
    }
    n = glm::normalize(inst.normal_to_world * n);
    // Two-sided: shade the side the ray sees.
    if (glm::dot(n, ray.dir) > 0.f) n = -n;
    return {ray.origin + hit.t * ray.dir, n};
}

// A shadow ray towards `light` from a surface point, and what the light adds there unless the
// ray is blocked; false when the light is behind the surface (or at the point).
bool shadow_ray(const Light& light, const glm::vec3& origin, const glm::vec3& normal, Ray& ray,
                glm::vec3& contribution) {
    glm::vec3 to_light = light.direction;
    float dist = std::numeric_limits<float>::infinity();
    float falloff = 1.f;
    if (light.type == Light::Type::point) {
        to_light = light.position - origin;
        dist = glm::length(to_light);
        if (dist <= 0.f) return false;
        to_light /= dist;
        falloff = light.intensity / (dist * dist);
    }
    const float cos_theta = glm::dot(normal, to_light);
    if (cos_theta <= 0.f) return false;  // the light is behind the surface
    ray.origin = origin;
    ray.dir = to_light;
    ray.tmax = dist;
    contribution = light.color * (cos_theta * falloff);
    return true;
}

// The colours of a block's pixels for one sample, from their primary rays and hits, and each
// pixel's shadow-ray work added to `work`. For each light in turn, the shadow rays of the block's
// lit pixels are traced as packets (occluded_packet), in pixel order with the light's cache; each
// pixel adds its lights in their order, as one pixel at a time would.
void shade_block(const Scene& scene, const Ray* rays, const float* times, const SceneHit* hits,
                 int n, RenderCounters& c, std::span<OccluderCache> caches, glm::vec3* colour,
                 uint64_t* work) {
    glm::vec3 origin[kTile], normal[kTile], light_sum[kTile];
    for (int i = 0; i < n; ++i) {
        if (!hits[i].found()) continue;
        const ShadingPoint sp = shading_point(scene, rays[i], hits[i], times ? times[i] : 0.f);
        // Offsetting along the normal keeps a shadow ray from hitting its own triangle.
        origin[i] = sp.position + sp.normal * (1e-4f * scene.scale);
        normal[i] = sp.normal;
        light_sum[i] = scene.ambient;
    }
    for (size_t l = 0; l < scene.lights.size(); ++l) {
        Ray shadow[kTile];
        glm::vec3 contribution[kTile];
        float shadow_time[kTile];
        int pixel[kTile], m = 0;
        for (int i = 0; i < n; ++i)
            if (hits[i].found() &&
                shadow_ray(scene.lights[l], origin[i], normal[i], shadow[m], contribution[m])) {
                shadow_time[m] = times ? times[i] : 0.f;
                pixel[m++] = i;
            }
        bool blocked[kTile];
        TraceCounters tests[kTile];
        occluded_packet(scene, shadow, m, blocked, tests, &caches[l], c.mesh_work.data(),
                        times ? shadow_time : nullptr);
        c.shadow_rays += uint64_t(m);
        for (int j = 0; j < m; ++j) {
            c.shadow += tests[j];
            work[pixel[j]] += tests[j].box_tests + tests[j].tri_tests;
            if (!blocked[j]) light_sum[pixel[j]] += contribution[j];
        }
    }
    for (int i = 0; i < n; ++i)
        colour[i] = hits[i].found()
                        ? scene.meshes[scene.instances[hits[i].inst].mesh].color * light_sum[i]
                        : scene.background;
}

// One block's pixels into `out`, in the block's order, with each pixel's work (box and triangle
// tests of its rays, per sample) in `cost`. A sample's primary rays of the block are traced as
// packets (trace_scene_packet), and then its shadow rays (shade_block).
void render_block(const Scene& scene, const Camera& cam, const RenderSettings& s,
                  const BlockPixels& b, RenderCounters& c, std::span<OccluderCache> caches,
                  glm::vec3* out, float* cost) {
    const uint32_t samples = uint32_t(s.samples);
    const int n = b.n;
    glm::vec3 sum[kTile] = {};
    uint64_t work[kTile] = {};
    const bool blur = scene.shutter.blurs();
    for (uint32_t k = 0; k < samples; ++k) {
        Ray rays[kTile];
        float times[kTile];
        for (int i = 0; i < n; ++i) {
            const uint32_t x = uint32_t(b.x[i]), y = uint32_t(b.y[i]);
            const glm::vec2 o =
                samples == 1 ? glm::vec2(0.5f) : sample_offset(x, y, s.frame, k, samples);
            rays[i] = cam.ray(float(x) + o.x, float(y) + o.y);
            if (blur) times[i] = sample_time(x, y, s.frame, k, samples);
        }
        const float* t = blur ? times : nullptr;
        SceneHit hits[kTile];
        TraceCounters primary[kTile];
        trace_scene_packet(scene, rays, n, hits, primary, nullptr, c.mesh_work.data(), t);
        c.primary_rays += uint64_t(n);
        for (int i = 0; i < n; ++i) {
            c.primary += primary[i];
            work[i] += primary[i].box_tests + primary[i].tri_tests;
        }
        glm::vec3 colour[kTile];
        shade_block(scene, rays, t, hits, n, c, caches, colour, work);
        for (int i = 0; i < n; ++i) sum[i] += colour[i];
    }
    for (int i = 0; i < n; ++i) {
        out[i] = sum[i] / float(samples);
        cost[i] = float(work[i]) / float(samples);
    }
}

}  // namespace

RenderCounters& RenderCounters::operator+=(const RenderCounters& o) {
    primary_rays += o.primary_rays;
    shadow_rays += o.shadow_rays;
    primary += o.primary;
    shadow += o.shadow;
    if (mesh_work.size() < o.mesh_work.size()) mesh_work.resize(o.mesh_work.size());
    for (size_t i = 0; i < o.mesh_work.size(); ++i) mesh_work[i] += o.mesh_work[i];
    return *this;
}

glm::vec2 sample_offset(uint32_t x, uint32_t y, uint32_t frame, uint32_t k, uint32_t n) {
    const uint32_t cols = uint32_t(std::ceil(std::sqrt(double(n))));
    const uint32_t rows = (n + cols - 1) / cols;
    const uint32_t h = hash32(hash32(hash32(hash32(x) ^ y) ^ frame) ^ k);
    const float jx = hash_unit(h), jy = hash_unit(hash32(h));
    // Rounding can carry (cols - 1 + jitter) / cols up to 1; keep the documented [0, 1).
    const float below_one = std::nextafter(1.f, 0.f);
    return {std::min((float(k % cols) + jx) / float(cols), below_one),
            std::min((float(k / cols) + jy) / float(rows), below_one)};
}

namespace {

// A bijection of [0, n) chosen by seed: a bijection of the smallest power-of-two range holding n
// (xor, odd multiplies and xor-shifts, each invertible on w bits), walked until it lands in range.
uint32_t shuffle(uint32_t i, uint32_t n, uint32_t seed) {
    if (n <= 1) return 0;
    const uint32_t mask = ~0u >> __builtin_clz(n - 1);
    do {
        i = (i ^ seed) & mask;
        i = (i * 0x9e3779b1u) & mask;
        i ^= i >> 3;
        i = (i * 0x85ebca6bu + (seed >> 11)) & mask;
        i ^= i >> 7;
        i = (i * 0xc2b2ae35u) & mask;
        i ^= i >> 5;
    } while (i >= n);
    return i;
}

}  // namespace

float sample_time(uint32_t x, uint32_t y, uint32_t frame, uint32_t k, uint32_t n) {
    const uint32_t pixel = hash32(hash32(hash32(x) ^ y) ^ frame);
    const uint32_t stratum = shuffle(k, n, hash32(pixel ^ 0x5bd1e995u));
    const float jitter = hash_unit(hash32(hash32(hash32(pixel ^ k))));
    const float below_one = std::nextafter(1.f, 0.f);
    return std::min((float(stratum) + jitter) / float(n), below_one);
}

Image render_frame(const Scene& scene, const RenderSettings& s, RenderCounters& counters,
                   std::vector<float>* cost) {
    Image img;
    img.width = s.width;
    img.height = s.height;
    img.rgb.assign(size_t(s.width) * s.height * 3, 0.f);
    if (cost) cost->assign(size_t(s.width) * s.height, 0.f);
    const Camera cam(scene.camera, s.width, s.height);
    tbb::combinable<RenderCounters> per_thread;
    // A tile is whole blocks, and each light's shadow rays keep one OccluderCache along a block,
    // started empty: so the work counted per pixel (the cost image, the counters) does not depend
    // on where the scheduler cuts the tiles.
    const int block_cols = (s.width + kBlockW - 1) / kBlockW;
    const int block_rows = (s.height + kBlockH - 1) / kBlockH;
    auto render_tile = [&](const tbb::blocked_range2d<int>& tile) {
        RenderCounters& c = per_thread.local();
        c.mesh_work.resize(scene.meshes.size());
        std::vector<OccluderCache> caches(scene.lights.size());
        for (int by = tile.rows().begin(); by < tile.rows().end(); ++by)
            for (int bx = tile.cols().begin(); bx < tile.cols().end(); ++bx) {
                std::fill(caches.begin(), caches.end(), OccluderCache{});
                const BlockPixels b = block_pixels(bx * kBlockW, by * kBlockH, s.width, s.height);
                glm::vec3 colour[kTile];
                float work[kTile];
                render_block(scene, cam, s, b, c, caches, colour, work);
                for (int i = 0; i < b.n; ++i) {
                    const size_t pixel = size_t(b.y[i]) * s.width + size_t(b.x[i]);
                    img.rgb[pixel * 3 + 0] = colour[i].x;
                    img.rgb[pixel * 3 + 1] = colour[i].y;
                    img.rgb[pixel * 3 + 2] = colour[i].z;
                    if (cost) (*cost)[pixel] = work[i];
                }
            }
    };
    tbb::parallel_for(tbb::blocked_range2d<int>(0, block_rows, kTile / kBlockH, 0, block_cols, 1),
                      render_tile);
    per_thread.combine_each([&](const RenderCounters& c) { counters += c; });
    return img;
}

Image cost_heat_map(const std::vector<float>& cost, int width, int height) {
    // Fixed stops from dark blue (0 tests) through cyan, green and yellow to red (kCostScale).
    static const glm::vec3 stops[] = {{0.02f, 0.02f, 0.25f},
                                      {0.0f, 0.6f, 0.9f},
                                      {0.1f, 0.8f, 0.2f},
                                      {0.95f, 0.9f, 0.1f},
                                      {0.9f, 0.1f, 0.05f}};
    constexpr int kStops = 5;
    Image img;
    img.width = width;
    img.height = height;
    img.rgb.resize(cost.size() * 3);
    for (size_t i = 0; i < cost.size(); ++i) {
        const float x = std::clamp(cost[i] / kCostScale, 0.f, 1.f) * float(kStops - 1);
        const int k = std::min(int(x), kStops - 2);
        const glm::vec3 c = glm::mix(stops[k], stops[k + 1], x - float(k));
        img.rgb[i * 3 + 0] = c.x;
        img.rgb[i * 3 + 1] = c.y;
        img.rgb[i * 3 + 2] = c.z;
    }
    return img;
}

}  // namespace dr
