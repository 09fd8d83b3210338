// The renderer in process, against analytic geometry: hard shadows of a box under a sun straight
// down, lights behind a surface, the inverse-square falloff of a point light, the pinhole
// camera's rays, and the stratified sample pattern.
#include <tbb/global_control.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <cstring>
#include <glm/gtc/matrix_transform.hpp>
#include <optional>
#include <set>

#include "policy/policy.h"
#include "render/render.h"
#include "scene/camera.h"
#include "scene/frame_update.h"
#include "scene/trace.h"
#include "test_support.h"
#include "trace/simd_isa.h"

using namespace dr;

namespace {

constexpr float kGroundTop = 0.05f;  // a ground box 0.1 thick centred at the origin

uint32_t add_box(Scene& s, const std::string& name, glm::vec3 size, glm::vec3 at, glm::vec3 color) {
    MeshObject obj;
    obj.name = name;
    obj.mesh = make_box(size.x, size.y, size.z);
    obj.color = color;
    obj.smooth = false;
    prepare_mesh_object(obj);
    s.meshes.push_back(std::move(obj));
    Instance inst;
    inst.mesh = uint32_t(s.meshes.size() - 1);
    set_transform(inst, glm::translate(glm::mat4(1), at));
    s.instances.push_back(inst);
    return inst.mesh;
}

// A 20 x 20 ground slab whose top is y = kGroundTop, seen straight down by a camera above
// (2, 6, 0), image top towards -z.
Scene ground_scene() {
    Scene s;
    add_box(s, "ground", {20, 0.1f, 20}, {0, 0, 0}, {0.6f, 0.7f, 0.8f});
    s.camera.fov_degrees = 40;
    s.camera.from = {2, 6, 0};
    s.camera.at = {2, 0, 0};
    s.camera.up = {0, 0, -1};
    s.ambient = glm::vec3(0.1f, 0.15f, 0.2f);
    s.scale = 20;
    return s;
}

Light sun(glm::vec3 direction, glm::vec3 color = glm::vec3(0.9f, 0.8f, 0.7f)) {
    Light l;
    l.type = Light::Type::direct;
    l.direction = glm::normalize(direction);
    l.color = color;
    return l;
}

constexpr int W = 64, H = 48;

Image render(Scene& s, RenderCounters* counters_out = nullptr) {
    update_scene(s, 0, 0.f, RebuildPolicy::parse("refit"), BuildOptions{});
    RenderSettings rs;
    rs.width = W;
    rs.height = H;
    rs.samples = 1;
    RenderCounters counters;
    Image img = render_frame(s, rs, counters);
    if (counters_out) *counters_out = counters;
    return img;
}

glm::vec3 pixel(const Image& img, int x, int y) {
    const float* p = &img.rgb[(size_t(y) * img.width + x) * 3];
    return {p[0], p[1], p[2]};
}

// Slab test of a ray against an axis-aligned box (the analytic oracle for "does the primary ray
// hit the floating box").
bool ray_hits_box(const Ray& r, glm::vec3 lo, glm::vec3 hi) {
    double t0 = 0, t1 = 1e30;
    for (int a = 0; a < 3; ++a) {
        const double inv = 1.0 / double(r.dir[a]);
        double ta = (lo[a] - r.origin[a]) * inv, tb = (hi[a] - r.origin[a]) * inv;
        if (ta > tb) std::swap(ta, tb);
        t0 = std::max(t0, ta);
        t1 = std::min(t1, tb);
    }
    return t0 <= t1;
}

// Where the ray meets the plane y = kGroundTop (the camera is above it, looking down).
std::optional<glm::dvec3> ground_point(const Ray& r) {
    if (r.dir.y >= 0) return std::nullopt;
    const double t = (double(kGroundTop) - r.origin.y) / double(r.dir.y);
    return glm::dvec3(r.origin) + t * glm::dvec3(r.dir);
}

bool near(glm::vec3 a, glm::vec3 b, float tol) {
    return std::abs(a.x - b.x) <= tol && std::abs(a.y - b.y) <= tol && std::abs(a.z - b.z) <= tol;
}

std::string str(glm::vec3 v) {
    return "(" + std::to_string(v.x) + ", " + std::to_string(v.y) + ", " + std::to_string(v.z) +
           ")";
}

}  // namespace

TEST_CASE("shading: shadows, lights behind the surface, point-light falloff", "[render]") {
    SECTION("a box under a sun straight down casts its footprint as a hard shadow") {
        Scene s = ground_scene();
        // A slab 1.6 x 0.1 x 1.6 floating at height 3: the camera, off to one side, sees most of
        // the ground under it.
        const glm::vec3 half(0.8f, 0.05f, 0.8f), centre(0, 3, 0);
        add_box(s, "slab", 2.f * half, centre, {0.9f, 0.2f, 0.2f});
        s.lights.push_back(sun({0, 1, 0}));
        const Image img = render(s);
        REQUIRE(img.width == W);
        REQUIRE(img.height == H);

        const Camera cam(s.camera, W, H);
        const glm::vec3 color = s.meshes[0].color;
        const glm::vec3 dark = color * s.ambient;
        const glm::vec3 lit = color * (s.ambient + s.lights[0].color * 1.f);
        // Two pixels' worth of ground at the centre of the image, as the margin around the
        // footprint.
        const double pixel_size = 2.0 * (6.0 - kGroundTop) * std::tan(glm::radians(20.0)) / H;
        const double margin = 2.0 * pixel_size;
        int n_dark = 0, n_lit = 0, n_slab = 0;
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) {
                const Ray r = cam.ray(float(x) + 0.5f, float(y) + 0.5f);
                const glm::vec3 v = pixel(img, x, y);
                INFO("pixel " << x << "," << y << " = " << str(v));
                if (ray_hits_box(r, centre - half, centre + half)) {
                    ++n_slab;
                    continue;
                }
                const auto g = ground_point(r);
                REQUIRE(g);
                const double ax = std::abs(g->x), az = std::abs(g->z);
                if (ax < half.x - margin && az < half.z - margin) {
                    CHECK(near(v, dark, 1e-6f));
                    ++n_dark;
                } else if (ax > half.x + margin || az > half.z + margin) {
                    CHECK(near(v, lit, 1e-6f));
                    ++n_lit;
                }
            }
        // The layout must give each class plenty of pixels.
        CHECK(n_dark > 100);
        CHECK(n_lit > 1000);
        CHECK(n_slab > 10);
    }
    SECTION("a light behind the surface contributes nothing: a sun from below gives ambient only") {
        Scene s = ground_scene();
        const glm::vec3 half(0.8f, 0.05f, 0.8f), centre(0, 3, 0);
        add_box(s, "slab", 2.f * half, centre, {0.9f, 0.2f, 0.2f});
        s.lights.push_back(sun({0, -1, 0}, glm::vec3(5)));
        const Image img = render(s);
        const Camera cam(s.camera, W, H);
        int n_ground = 0, n_slab = 0;
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) {
                const Ray r = cam.ray(float(x) + 0.5f, float(y) + 0.5f);
                const bool slab = ray_hits_box(r, centre - half, centre + half);
                const glm::vec3 color = s.meshes[slab ? 1 : 0].color;
                const glm::vec3 v = pixel(img, x, y);
                INFO("pixel " << x << "," << y << " = " << str(v));
                CHECK(near(v, color * s.ambient, 1e-6f));
                ++(slab ? n_slab : n_ground);
            }
        CHECK(n_ground > 1000);
        CHECK(n_slab > 10);

        // A control: the same sun from above lights the ground.
        Scene lit = ground_scene();
        lit.lights.push_back(sun({0, 1, 0}, glm::vec3(5)));
        const Image img2 = render(lit);
        const glm::vec3 c = lit.meshes[0].color;
        CHECK(near(pixel(img2, W - 2, H / 2), c * (lit.ambient + glm::vec3(5)), 1e-5f));
    }
    SECTION("a point light falls off with distance squared") {
        Scene s = ground_scene();
        Light l;
        l.type = Light::Type::point;
        l.position = {2, 1.5f, 0};
        l.color = {1, 0.9f, 0.8f};
        l.intensity = 3;
        s.lights.push_back(l);
        const Image img = render(s);
        const Camera cam(s.camera, W, H);
        const glm::dvec3 color = s.meshes[0].color, ambient = s.ambient;
        // The renderer's shadow-ray origin sits this far above the surface.
        const double lift = 1e-4 * s.scale;

        // Irradiance from the light, analytically: I cos(theta) / d^2.
        auto expected = [&](int x, int y) {
            const Ray r = cam.ray(float(x) + 0.5f, float(y) + 0.5f);
            const glm::dvec3 p = *ground_point(r) + glm::dvec3(0, lift, 0);
            const glm::dvec3 to = glm::dvec3(l.position) - p;
            const double d = glm::length(to);
            const double e = double(l.intensity) * (to.y / d) / (d * d);
            return std::pair<glm::dvec3, double>{color * (ambient + glm::dvec3(l.color) * e), e};
        };
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) {
                const glm::dvec3 want = expected(x, y).first;
                const glm::vec3 v = pixel(img, x, y);
                INFO("pixel " << x << "," << y << " = " << str(v));
                for (int c = 0; c < 3; ++c) CHECK(double(v[c]) == Approx(want[c]).epsilon(2e-5));
            }

        // Two pixels: under the light and near a corner. The light's share of their values is in
        // the ratio of cos/d^2 -- not of 1/d, 1/d^3 or cos alone.
        auto light_part = [&](int x, int y) {
            return double(pixel(img, x, y).x) / color.x - ambient.x;
        };
        const int ax = W / 2, ay = H / 2, bx = 3, by = 3;
        const double ratio = light_part(ax, ay) / light_part(bx, by);
        const double want = expected(ax, ay).second / expected(bx, by).second;
        CHECK(ratio == Approx(want).epsilon(1e-4));
        CHECK(want > 10);  // the pixels are far enough apart for the falloff to matter
        {
            const Ray ra = cam.ray(ax + 0.5f, ay + 0.5f), rb = cam.ray(bx + 0.5f, by + 0.5f);
            const double da = glm::length(glm::dvec3(l.position) - *ground_point(ra));
            const double db = glm::length(glm::dvec3(l.position) - *ground_point(rb));
            CHECK(std::abs(ratio - db / da) > 0.5 * ratio);  // inverse-linear would be wrong
        }
    }
    SECTION("a point light is shadowed only by what lies between it and the point") {
        Scene s = ground_scene();
        // A small slab between the light and the ground below it.
        const glm::vec3 half(0.3f, 0.02f, 0.3f), centre(2, 1.0f, 0);
        add_box(s, "slab", 2.f * half, centre, glm::vec3(0.5f));
        Light l;
        l.type = Light::Type::point;
        l.position = {2, 2.0f, 0};
        l.intensity = 2;
        s.lights.push_back(l);
        // Seen from below the slab would hide its shadow, so look from the side at a slant.
        s.camera.from = {5, 3, 0};
        s.camera.at = {2, 0, 0};
        s.camera.up = {0, 1, 0};
        const Image img = render(s);
        const Camera cam(s.camera, W, H);
        const glm::vec3 color = s.meshes[0].color;
        int n_dark = 0, n_lit = 0;
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) {
                const Ray r = cam.ray(float(x) + 0.5f, float(y) + 0.5f);
                if (ray_hits_box(r, centre - half, centre + half)) continue;
                const auto g = ground_point(r);
                if (!g || std::abs(g->x) > 9 || std::abs(g->z) > 9) continue;
                // The slab's shadow: the segment from the ground point to the light crosses the
                // slab's plane inside the slab (with a margin of 0.05 either way).
                const glm::dvec3 L(l.position);
                const double k = (double(centre.y) - g->y) / (L.y - g->y);
                const glm::dvec3 q = *g + k * (L - *g);
                const double qx = std::abs(q.x - centre.x), qz = std::abs(q.z - centre.z);
                const glm::vec3 v = pixel(img, x, y);
                INFO("pixel " << x << "," << y << " = " << str(v));
                if (qx < half.x - 0.05 && qz < half.z - 0.05) {
                    CHECK(near(v, color * s.ambient, 1e-6f));
                    ++n_dark;
                } else if (qx > half.x + 0.05 || qz > half.z + 0.05) {
                    CHECK(v.x > color.x * s.ambient.x + 1e-3f);
                    ++n_lit;
                }
            }
        CHECK(n_dark > 20);
        CHECK(n_lit > 500);
    }
}

TEST_CASE("camera rays, sample offsets and misses", "[render][camera]") {
    SECTION(
        "camera rays: centre on `at`, top edge at fov/2, right edge at atan(tan(fov/2) aspect)") {
        struct Case {
            CameraSpec spec;
            int w, h;
        };
        std::vector<Case> cases;
        {
            CameraSpec c;  // the defaults
            cases.push_back({c, 64, 48});
            c.fov_degrees = 60;
            c.from = {1, 0.5f, 2};
            c.at = {0, 0.5f, 0};
            cases.push_back({c, 800, 600});
            cases.push_back({c, 30, 70});
            c.aspect = 2.5f;  // explicit, not the image's
            cases.push_back({c, 64, 48});
            c = CameraSpec{};
            c.fov_degrees = 25;
            c.from = {-3, 4, 1};
            c.at = {0.5f, -1, 2};
            c.up = {0.2f, 1, 0.1f};  // not orthogonal to the view direction
            cases.push_back({c, 100, 50});
            c.fov_degrees = 120;
            cases.push_back({c, 48, 64});
        }
        for (const Case& c : cases) {
            const CameraSpec& sp = c.spec;
            INFO("fov " << sp.fov_degrees << " aspect " << sp.aspect << " image " << c.w << "x"
                        << c.h);
            const Camera cam(sp, c.w, c.h);
            const float w = float(c.w), h = float(c.h);
            const double half = glm::radians(double(sp.fov_degrees)) / 2;
            const double aspect = sp.aspect > 0 ? sp.aspect : double(c.w) / double(c.h);
            const glm::dvec3 fwd = glm::normalize(glm::dvec3(sp.at) - glm::dvec3(sp.from));
            const glm::dvec3 right = glm::normalize(glm::cross(fwd, glm::dvec3(sp.up)));
            const glm::dvec3 up = glm::cross(right, fwd);
            auto angle = [](glm::dvec3 a, glm::dvec3 b) {
                return std::acos(
                    std::clamp(glm::dot(glm::normalize(a), glm::normalize(b)), -1.0, 1.0));
            };

            const Ray centre = cam.ray(w / 2, h / 2);
            CHECK(glm::dvec3(centre.origin) == glm::dvec3(sp.from));
            CHECK(glm::length(glm::dvec3(centre.dir) - fwd) < 1e-6);
            CHECK(glm::length(centre.dir) == Approx(1).margin(1e-6));

            const Ray top = cam.ray(w / 2, 0);
            CHECK(angle(top.dir, centre.dir) == Approx(half).margin(1e-5));
            CHECK(glm::dot(glm::dvec3(top.dir), up) > 0);  // image top is towards `up`
            CHECK(std::abs(glm::dot(glm::dvec3(top.dir), right)) < 1e-6);

            const Ray bottom = cam.ray(w / 2, h);
            CHECK(angle(bottom.dir, centre.dir) == Approx(half).margin(1e-5));
            CHECK(glm::dot(glm::dvec3(bottom.dir), up) < 0);

            const Ray right_edge = cam.ray(w, h / 2);
            CHECK(angle(right_edge.dir, centre.dir) ==
                  Approx(std::atan(std::tan(half) * aspect)).margin(1e-5));
            CHECK(glm::dot(glm::dvec3(right_edge.dir), right) > 0);  // right is forward x up
            CHECK(std::abs(glm::dot(glm::dvec3(right_edge.dir), up)) < 1e-6);

            const Ray left_edge = cam.ray(0, h / 2);
            CHECK(angle(left_edge.dir, centre.dir) ==
                  Approx(std::atan(std::tan(half) * aspect)).margin(1e-5));
            CHECK(glm::dot(glm::dvec3(left_edge.dir), right) < 0);

            // A pinhole: any image point's ray, in camera coordinates, has tangents linear in x, y.
            for (auto [px, py] : {std::pair{0.f, 0.f}, {w, h}, {0.25f * w, 0.8f * h}}) {
                const glm::dvec3 d(cam.ray(px, py).dir);
                const double f = glm::dot(d, fwd);
                CHECK(glm::dot(d, right) / f ==
                      Approx((2.0 * px / w - 1.0) * std::tan(half) * aspect).margin(1e-5));
                CHECK(glm::dot(d, up) / f ==
                      Approx((1.0 - 2.0 * py / h) * std::tan(half)).margin(1e-5));
            }
        }
    }
    SECTION(
        "sample offsets: one per cell of a stratified grid, inside the unit square, hashed not "
        "random") {
        for (uint32_t n : {1u, 2u, 4u, 6u, 9u, 16u}) {
            const uint32_t cols = uint32_t(std::ceil(std::sqrt(double(n))));
            const uint32_t rows = (n + cols - 1) / cols;
            for (uint32_t frame : {0u, 7u})
                for (uint32_t x : {0u, 13u})
                    for (uint32_t y : {0u, 5u}) {
                        std::set<std::pair<int, int>> cells;
                        for (uint32_t k = 0; k < n; ++k) {
                            const glm::vec2 o = sample_offset(x, y, frame, k, n);
                            INFO("n " << n << " k " << k << " offset " << o.x << " " << o.y);
                            CHECK(o.x >= 0.f);
                            CHECK(o.x < 1.f);
                            CHECK(o.y >= 0.f);
                            CHECK(o.y < 1.f);
                            const int cx = int(o.x * float(cols)), cy = int(o.y * float(rows));
                            CHECK(cx == int(k % cols));
                            CHECK(cy == int(k / cols));
                            cells.insert({cx, cy});
                            const glm::vec2 again = sample_offset(x, y, frame, k, n);
                            CHECK(again == o);
                        }
                        CHECK(cells.size() == n);
                    }
        }
        // The jitter depends on the pixel and the frame.
        int differ_frame = 0, differ_pixel = 0;
        for (uint32_t k = 0; k < 8; ++k) {
            differ_frame += sample_offset(3, 4, 0, k, 8) != sample_offset(3, 4, 1, k, 8);
            differ_pixel += sample_offset(3, 4, 0, k, 8) != sample_offset(4, 3, 0, k, 8);
        }
        CHECK(differ_frame >= 6);
        CHECK(differ_pixel >= 6);
    }
    SECTION("render_frame: a miss is the background, and the image has the requested size") {
        Scene s = ground_scene();
        s.camera.from = {0, 1, 0};
        s.camera.at = {0, 2, 0.5f};  // looking up, away from the ground
        s.camera.up = {0, 0, 1};
        s.background = {0.25f, 0.5f, 0.75f};
        RenderCounters counters;
        const Image img = render(s, &counters);
        REQUIRE(img.rgb.size() == size_t(W) * H * 3);
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) REQUIRE(pixel(img, x, y) == s.background);
        CHECK(counters.primary_rays == uint64_t(W) * H);
        CHECK(counters.shadow_rays == 0);
    }
}

TEST_CASE("sample offsets stay below 1 when the jitter is close to 1", "[render]") {
    // (cell + jitter) / cols in float rounds up to exactly 1 when jitter = 1 - 2^-24 and
    // cell = cols - 1: outside the documented [0, 1). These inputs (found by a search over
    // pixels for n = 16) hit that case; sample_offset must clamp them below 1.
    const glm::vec2 a = sample_offset(877, 1314, 0, 15, 16);
    CHECK(a.y < 1.f);
    const glm::vec2 b = sample_offset(1137, 3559, 0, 15, 16);
    CHECK(b.x < 1.f);
}

TEST_CASE("rendered pixels, cost image and counters do not depend on the thread count",
          "[render]") {
    // Shadow rays keep occluder caches along spans of pixels, so the work counted per pixel
    // depends on its neighbours: it must not depend on how the scheduler cuts the tiles. A width
    // that is no multiple of the tile, two suns and a slab casting shadows on the ground.
    Scene s = ground_scene();
    add_box(s, "slab", {1.6f, 0.1f, 1.6f}, {0, 3, 0}, {0.9f, 0.2f, 0.2f});
    s.lights.push_back(sun({0, 1, 0}));
    s.lights.push_back(sun({0.3f, 1, 0.2f}));
    update_scene(s, 0, 0.f, RebuildPolicy::parse("refit"), BuildOptions{});
    RenderSettings rs;
    rs.width = 101;
    rs.height = 37;
    struct Result {
        Image img;
        std::vector<float> cost;
        RenderCounters counters;
    };
    auto render_with = [&](int threads) {
        tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
        Result r;
        r.img = render_frame(s, rs, r.counters, &r.cost);
        return r;
    };
    const Result one = render_with(1);
    CHECK(one.counters.shadow_rays > 0);
    for (int threads : {2, 3}) {
        INFO(threads << " threads");
        const Result many = render_with(threads);
        CHECK(many.img.rgb == one.img.rgb);
        CHECK(many.cost == one.cost);
        CHECK(many.counters.work() == one.counters.work());
    }
}

TEST_CASE("every pixel of a rendered frame is its own camera ray's, whatever the image's size",
          "[render]") {
    // Pixels are traced in blocks of packets and written back from them: with no lights, a hit
    // pixel is exactly its instance's colour times the ambient light and a miss the background,
    // so each pixel can be checked against its own ray traced alone. Sizes that cut blocks at
    // the right and bottom edges, a single pixel, and a single row and column.
    Scene s;
    add_box(s, "left", {1.2f, 0.8f, 1.f}, {-0.9f, 0.3f, 0}, {0.9f, 0.2f, 0.1f});
    add_box(s, "right", {0.7f, 1.5f, 0.6f}, {0.8f, -0.2f, 0.3f}, {0.1f, 0.8f, 0.3f});
    add_box(s, "back", {3.f, 0.4f, 0.5f}, {0, 0.9f, -2.f}, {0.2f, 0.3f, 0.9f});
    s.camera.from = {0.3f, 0.2f, 5};
    s.camera.at = {0, 0, 0};
    s.camera.fov_degrees = 45;
    s.ambient = glm::vec3(0.5f, 0.25f, 0.75f);
    s.background = glm::vec3(0.01f, 0.02f, 0.03f);
    update_scene(s, 0, 0.f, RebuildPolicy::parse("refit"), BuildOptions{});
    for (auto [w, h] : {std::pair{29, 13}, {64, 48}, {1, 1}, {37, 1}, {1, 23}, {8, 2}, {5, 3}}) {
        INFO(w << "x" << h);
        RenderSettings rs;
        rs.width = w;
        rs.height = h;
        RenderCounters counters;
        const Image img = render_frame(s, rs, counters);
        REQUIRE(img.rgb.size() == size_t(w) * h * 3);
        CHECK(counters.primary_rays == uint64_t(w) * h);
        const Camera cam(s.camera, w, h);
        size_t hits = 0, wrong = 0;
        for (int y = 0; y < h; ++y)
            for (int x = 0; x < w; ++x) {
                TraceCounters c;
                const SceneHit hit = trace_scene(s, cam.ray(float(x) + 0.5f, float(y) + 0.5f), c);
                const glm::vec3 expected =
                    hit.found() ? s.meshes[s.instances[hit.inst].mesh].color * s.ambient
                                : s.background;
                hits += hit.found();
                wrong += pixel(img, x, y) != expected;
            }
        CHECK(wrong == 0);
        if (w * h > 100) CHECK(hits > 0);
        if (w * h > 100) CHECK(hits < size_t(w) * h);
    }
}

namespace {

// The ground, and `copies` instances of one torus, rotated, scaled and moved.
Scene instanced_scene(int copies) {
    Scene s = ground_scene();
    MeshObject torus;
    torus.name = "torus";
    torus.mesh = make_torus(1.f, 0.35f, 28, 14);
    prepare_mesh_object(torus);
    s.meshes.push_back(std::move(torus));
    for (int k = 0; k < copies; ++k) {
        Instance inst;
        inst.mesh = 1;
        const float a = 0.7f * float(k);
        glm::mat4 m = glm::translate(
            glm::mat4(1),
            {2.f + 1.6f * std::cos(a), 0.6f + 0.2f * float(k % 3), 1.6f * std::sin(a)});
        m = glm::rotate(m, a, glm::normalize(glm::vec3(1, 2, 0.5f)));
        m = glm::scale(m, glm::vec3(0.5f + 0.1f * float(k % 4)));
        set_transform(inst, m);
        s.instances.push_back(inst);
    }
    return s;
}

// body(scene, camera) on instanced_scene(n) for each n of `copies`, changed by prepare(scene) and
// refit at frame 0, under every instruction set this CPU has (the chosen one restored after).
template <class Prepare, class Body>
void for_each_instanced_scene(std::initializer_list<int> copies, Prepare&& prepare, Body&& body) {
    const SimdIsa chosen = trace_isa();
    for (int n : copies) {
        Scene s = instanced_scene(n);
        prepare(s);
        update_scene(s, 0, 0.f, RebuildPolicy::parse("refit"), BuildOptions{});
        const Camera cam(s.camera, 96, 64);
        for (SimdIsa isa : kSimdIsas) {
            if (!cpu_supports(isa)) continue;
            set_trace_isa(isa);
            INFO(n << " instances, " << to_string(isa));
            body(s, cam);
        }
    }
    set_trace_isa(chosen);
}

}  // namespace

TEST_CASE("camera and shadow rays traced as packets through a scene hit what single rays hit",
          "[render]") {
    const auto as_made = [](Scene&) {};
    for_each_instanced_scene({1, 5, 12}, as_made, [](const Scene& s, const Camera& cam) {
        size_t differ = 0, hits = 0, spans = 0, shadow_differ = 0, shadowed = 0;
        for (int y = 0; y < 64; ++y)
            for (int x0 = 0; x0 < 96; x0 += 12) {  // spans of 12: a packet of 8, then of 4
                Ray rays[12];
                for (int i = 0; i < 12; ++i)
                    rays[i] = cam.ray(float(x0 + i) + 0.3f, float(y) + 0.6f);
                SceneHit packed[12];
                TraceCounters work[12];
                trace_scene_packet(s, rays, 12, packed, work);
                ++spans;
                // The hits' shadow rays towards a sun, as packets and one by one.
                Ray shadows[12];
                int lit = 0;
                for (int i = 0; i < 12; ++i)
                    if (packed[i].found()) {
                        shadows[lit].origin =
                            rays[i].origin + packed[i].t * rays[i].dir - rays[i].dir * 1e-3f;
                        shadows[lit++].dir = glm::normalize(glm::vec3(0.4f, 1.f, 0.3f));
                    }
                bool blocked[12];
                TraceCounters shadow_work[12];
                OccluderCache cache;
                occluded_packet(s, shadows, lit, blocked, shadow_work, &cache);
                for (int i = 0; i < lit; ++i) {
                    TraceCounters c;
                    shadow_differ += occluded(s, shadows[i], c) != blocked[i];
                    shadowed += blocked[i];
                }
                for (int i = 0; i < 12; ++i) {
                    TraceCounters c;
                    const SceneHit single = trace_scene(s, rays[i], c);
                    differ += std::memcmp(&single, &packed[i], sizeof(SceneHit)) != 0;
                    hits += single.found();
                    // A ray that hit was tested against at least one box and triangle.
                    if (single.found()) CHECK((work[i].box_tests > 0 && work[i].tri_tests > 0));
                }
            }
        CHECK(differ == 0);
        CHECK(hits > spans);  // the instances fill a good part of the image
        CHECK(shadow_differ == 0);
        CHECK(shadowed > 0);
        CHECK(shadowed < hits);
    });
}

TEST_CASE("a scene hit reports its triangle's world-space geometric normal, single and in packets",
          "[render]") {
    const glm::vec3 untouched(7.f, -3.f, 5.f);
    // Every third copy mirrored and stretched, so that the normal matrix is neither a rotation nor
    // orientation-preserving there.
    const auto mirror_some = [](Scene& s) {
        for (size_t k = 0; k < s.instances.size(); k += 3)
            set_transform(s.instances[k],
                          glm::scale(s.instances[k].to_world, glm::vec3(1.3f, -0.6f, 0.9f)));
    };
    for_each_instanced_scene({5, 12}, mirror_some, [&](const Scene& s, const Camera& cam) {
        size_t hits = 0, misses = 0, mirrored = 0, differ = 0, wrong = 0;
        // Rows of the image, and a last one of rays up into the empty sky above it.
        for (int y = 0; y <= 64; ++y)
            for (int x0 = 0; x0 < 96; x0 += 12) {  // spans of 12: a packet of 8, then of 4
                Ray rays[12];
                for (int i = 0; i < 12; ++i) {
                    rays[i] = cam.ray(float(x0 + i) + 0.3f, float(y) + 0.6f);
                    if (y == 64) rays[i].dir = glm::normalize(glm::vec3(0.01f * float(i), 1, 0));
                }
                SceneHit packed[12];
                TraceCounters work[12];
                glm::vec3 packed_normals[12];
                std::fill(packed_normals, packed_normals + 12, untouched);
                trace_scene_packet(s, rays, 12, packed, work, packed_normals);
                for (int i = 0; i < 12; ++i) {
                    TraceCounters c;
                    glm::vec3 normal = untouched;
                    const SceneHit h = trace_scene(s, rays[i], c, &normal);
                    differ += std::memcmp(&h, &packed[i], sizeof h) != 0 ||
                              std::memcmp(&normal, &packed_normals[i], sizeof normal) != 0;
                    if (!h.found()) {
                        ++misses;
                        wrong += normal != untouched;
                        continue;
                    }
                    ++hits;
                    // The oracle: the cross product of the triangle's world-space edges, whose
                    // direction the normal must have (reversed where to_world mirrors).
                    const Instance& inst = s.instances[h.inst];
                    const TriangleMesh& mesh = s.meshes[inst.mesh].mesh;
                    const glm::uvec3 t = mesh.indices[h.prim];
                    glm::dvec3 p[3];
                    for (int v = 0; v < 3; ++v)
                        p[v] = glm::dvec3(inst.to_world * glm::vec4(mesh.current[t[v]], 1.f));
                    const glm::dvec3 edges = glm::cross(p[1] - p[0], p[2] - p[0]);
                    const bool mirror = glm::determinant(glm::mat3(inst.to_world)) < 0.f;
                    mirrored += mirror;
                    const double along =
                        glm::dot(glm::normalize(glm::dvec3(normal)), glm::normalize(edges));
                    wrong += (mirror ? -along : along) < 1.0 - 1e-5;
                }
            }
        CHECK(differ == 0);
        CHECK(wrong == 0);
        CHECK(hits > 200);
        CHECK(mirrored > 20);
        CHECK(misses > 0);
    });
}

// Packets walk the top-level tree as single rays do, so the tree that every frame maintains is
// the one rays use: a ray that misses every instance's world box tests no mesh tree, and counts
// the same top-level tests in a packet as alone, for any number of instances.
TEST_CASE("packets of rays walk the top-level tree: rays missing every instance test no mesh",
          "[render]") {
    const auto as_made = [](Scene&) {};
    for_each_instanced_scene({1, 5, 12}, as_made, [](const Scene& s, const Camera& cam) {
        size_t missed = 0, differ = 0, mesh_tested = 0;
        for (int x0 = 0; x0 < 96; x0 += 8) {
            // Rays from the eye, past the scene: up into the sky, and away from it.
            for (float up : {1.f, -1.f}) {
                Ray rays[8];
                for (int i = 0; i < 8; ++i) {
                    rays[i] = cam.ray(float(x0 + i) + 0.5f, 0.5f);
                    rays[i].dir = up > 0 ? glm::normalize(glm::vec3(0.01f * float(x0 + i), 1, 0.2f))
                                         : -rays[i].dir;
                }
                SceneHit packed[8];
                TraceCounters work[8];
                trace_scene_packet(s, rays, 8, packed, work);
                bool blocked[8];
                TraceCounters shadow_work[8];
                occluded_packet(s, rays, 8, blocked, shadow_work);
                for (int i = 0; i < 8; ++i) {
                    TraceCounters single, single_shadow;
                    const SceneHit h = trace_scene(s, rays[i], single);
                    const bool b = occluded(s, rays[i], single_shadow);
                    if (h.found() || b) continue;
                    ++missed;
                    mesh_tested += single.tri_tests != 0;  // instances are the top tree's prims
                    differ += work[i].box_tests != single.box_tests ||
                              work[i].tri_tests != single.tri_tests ||
                              shadow_work[i].box_tests != single_shadow.box_tests ||
                              shadow_work[i].tri_tests != single_shadow.tri_tests || blocked[i];
                }
            }
        }
        CHECK(missed > 100);
        CHECK(mesh_tested == 0);
        CHECK(differ == 0);
    });
}
