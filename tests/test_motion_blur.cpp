// Motion blur at the scene level: the shutter keys of sequence files and their errors, sample
// times stratified over the shutter, each animated mesh's positions and normals at the shutter's
// steps against the deformers and normals recomputed from scratch; a sweeping triangle's coverage
// against the analytic fraction of the shutter; blurred rays against brute force over every
// triangle moved to their time; zero-length and motionless shutters against sharp frames; the
// same pixels under every policy, thread count, instruction set and split; the work counted.
#include <tbb/global_control.h>
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <set>
#include <span>
#include <string>
#include <vector>

#include "geom/motion_time.h"
#include "io/sequence.h"
#include "policy/policy.h"
#include "render/render.h"
#include "render_support.h"
#include "scene/frame_update.h"
#include "scene/trace.h"
#include "test_support.h"
#include "trace/simd_isa.h"

using namespace dr;

namespace {

const char* kBall =
    "[[lights]]\ntype = \"direct\"\ndirection = [-1, 2, 1]\n"
    "[[meshes]]\nname = \"ball\"\nicosphere = { level = 2 }\n"
    "deform = [{ type = \"wave\", amplitude = 0.2, wavelength = 0.7, speed = 3 }]\n";

std::string load_error(const std::string& path) {
    try {
        load_sequence(path);
    } catch (const InputError& e) {
        return e.what();
    }
    return "<no error>";
}

}  // namespace

TEST_CASE("camera.shutter and camera.motion_steps default to a sharp frame and read as written",
          "[motion_blur]") {
    drtest::TempDir dir;
    const Sequence plain = load_sequence(dir.write("plain.toml", kBall));
    CHECK(plain.scene.shutter.open == 0.f);
    CHECK(plain.scene.shutter.close == 0.f);
    CHECK(plain.scene.shutter.steps == 2);
    CHECK(!plain.scene.shutter.blurs());
    const Sequence blur = load_sequence(
        dir.write("blur.toml",
                  "frames = { fps = 12 }\ncamera = { shutter = [-0.25, 0.5], motion_steps = 4 }\n" +
                      std::string(kBall)));
    const Shutter& s = blur.scene.shutter;
    CHECK(s.open == -0.25f);
    CHECK(s.close == 0.5f);
    CHECK(s.steps == 4);
    CHECK(s.blurs());
    // Step s is at open + s / (steps - 1) * (close - open) frames from the frame's time.
    CHECK(s.step_time(1.f, 0) == Approx(1.f - 0.25f / 12));
    CHECK(s.step_time(1.f, 1) == Approx(1.f));
    CHECK(s.step_time(1.f, 3) == Approx(1.f + 0.5f / 12));
}

TEST_CASE("bad shutter keys are one-line errors naming the key", "[motion_blur]") {
    drtest::TempDir dir;
    struct Bad {
        std::string camera, key, what;
    };
    const std::vector<Bad> cases = {
        {"shutter = [0.5, 0.25]", "camera.shutter", "close must not come before open"},
        {"shutter = [0.5]", "camera.shutter", "expected [open, close]"},
        {"shutter = 0.5", "camera.shutter", "expected [open, close]"},
        {"shutter = [0, \"a\"]", "camera.shutter", "expected [open, close]"},
        {"shutter = [-2, 0]", "camera.shutter", "from -1 to 1"},
        {"motion_steps = 1", "camera.motion_steps", "from 2 to 64"},
        {"motion_steps = 65", "camera.motion_steps", "from 2 to 64"},
        {"motion_steps = 2.5", "camera.motion_steps", "whole number"},
    };
    for (const Bad& b : cases) {
        INFO(b.camera);
        const std::string path =
            dir.write("bad.toml", "[camera]\n" + b.camera + "\n" + std::string(kBall));
        const std::string e = load_error(path);
        CHECK(e.find(path + ":2:") == 0);
        CHECK(e.find(b.key + ":") != std::string::npos);
        CHECK(e.find(b.what) != std::string::npos);
        CHECK(e.find('\n') == std::string::npos);
    }
}

TEST_CASE("sample times put one sample in each stratum of the shutter", "[motion_blur]") {
    for (uint32_t n : {1u, 2u, 3u, 7u, 16u, 33u, 100u}) {
        INFO(n << " samples");
        for (uint32_t pixel = 0; pixel < 40; ++pixel) {
            std::set<uint32_t> strata;
            for (uint32_t k = 0; k < n; ++k) {
                const float t = sample_time(pixel % 7, pixel / 7, 3, k, n);
                REQUIRE(t >= 0.f);
                REQUIRE(t < 1.f);
                strata.insert(uint32_t(t * float(n)));
                CHECK(t == sample_time(pixel % 7, pixel / 7, 3, k, n));
            }
            CHECK(strata.size() == n);
        }
    }
    // The order of the strata differs between pixels and frames.
    std::set<std::vector<uint32_t>> orders;
    for (uint32_t frame = 0; frame < 4; ++frame)
        for (uint32_t x = 0; x < 4; ++x) {
            std::vector<uint32_t> order;
            for (uint32_t k = 0; k < 8; ++k)
                order.push_back(uint32_t(sample_time(x, 0, frame, k, 8) * 8));
            orders.insert(order);
        }
    CHECK(orders.size() > 8);
}

TEST_CASE("a blurred frame's steps are the deformers at each step's time, with their normals",
          "[motion_blur]") {
    drtest::TempDir dir;
    for (const char* normals : {"smooth", "face"}) {
        INFO("normals " << normals);
        Sequence seq = load_sequence(dir.write(
            "blur.toml",
            "frames = { fps = 10 }\ncamera = { shutter = [-0.5, 0.5], motion_steps = 3 }\n" +
                std::string(kBall) + "normals = \"" + normals + "\"\n"));
        MeshObject& obj = seq.scene.meshes[0];
        const float t = seq.settings.time_of(2);
        move_mesh_steps(obj, t, seq.scene.shutter);
        REQUIRE(obj.motion.positions.size() == 3);
        REQUIRE(obj.step_normals.size() == 3);
        for (int s = 0; s < 3; ++s) {
            std::vector<glm::vec3> expect(obj.mesh.rest.size());
            const float ts = t + (-0.5f + 0.5f * float(s)) / 10.f;
            anim::deform(obj.mesh.rest, obj.rest_info, obj.deformers, ts, expect);
            CHECK(drtest::max_error(obj.motion.positions[size_t(s)], expect) <= 1e-6f);
            // Normals from scratch: the mesh moved to the step, its normals recomputed.
            obj.mesh.current.swap(expect);
            update_normals(obj);
            CHECK(obj.normals == obj.step_normals[size_t(s)]);
            obj.mesh.current.swap(expect);
        }
        // The steps differ: the wave moves across the shutter.
        CHECK(obj.motion.positions[0] != obj.motion.positions[2]);
    }
}

namespace {

// Moves every point by velocity * t: a sweep, linear in time.
class Slide : public anim::Deformer {
  public:
    explicit Slide(glm::vec3 velocity) : v_(velocity) {}
    void apply(std::span<glm::vec3> points, const anim::RestInfo&, float t) const override {
        for (glm::vec3& p : points) p += v_ * t;
    }

  private:
    glm::vec3 v_;
};

// The integral over [0, 1] of clamp(a + b x, 0, 1).
double clamped_line_integral(double a, double b) {
    auto ramp = [](double s) { return s <= 0 ? 0 : s <= 1 ? s * s / 2 : s - 0.5; };
    if (std::abs(b) < 1e-12) return std::clamp(a, 0.0, 1.0);
    return (ramp(a + b) - ramp(a)) / b;
}

// A white triangle at z = 0 left of x = 0 (near y = 0) sliding along +x at `speed` per second,
// seen head-on from z = 5, lit by ambient light 1 alone over a black background: a pixel's value
// is the fraction of its samples that hit the triangle. One frame a second, shutter [0, 1].
Scene sweep_scene(float speed, int steps) {
    Scene s;
    MeshObject obj;
    obj.name = "sweep";
    obj.mesh = drtest::from_arrays({{0, -20, 0}, {0, 20, 0}, {-40, 0, 0}}, {{0, 1, 2}});
    obj.color = glm::vec3(1);
    obj.smooth = false;
    obj.deformers.push_back(std::make_unique<Slide>(glm::vec3(speed, 0, 0)));
    prepare_mesh_object(obj);
    s.meshes.push_back(std::move(obj));
    Instance inst;
    set_transform(inst, glm::mat4(1));
    s.instances.push_back(inst);
    s.camera.from = {0, 0, 5};
    s.camera.at = {0, 0, 0};
    s.ambient = glm::vec3(1);
    s.background = glm::vec3(0);
    s.shutter = {0.f, 1.f, steps, 1.0};
    return s;
}

// Every triangle of every instance at `time` (vertices lerp_step'd between the steps around it,
// as geom/motion_time.h puts them), the closest by (t, instance, triangle).
SceneHit brute_scene(const Scene& scene, const Ray& ray, float time) {
    SceneHit best;
    for (uint32_t i = 0; i < scene.instances.size(); ++i) {
        const Instance& inst = scene.instances[i];
        const MeshObject& obj = scene.meshes[inst.mesh];
        TriangleMesh m = obj.mesh;
        if (obj.blurred()) {
            const StepTime st = step_time(time, obj.motion.steps());
            const auto& a = obj.motion.positions[size_t(st.segment)];
            const auto& b = obj.motion.positions[size_t(st.segment) + 1];
            for (size_t v = 0; v < m.current.size(); ++v)
                m.current[v] = lerp_step(a[v], b[v], st.f);
        }
        Ray local = ray;
        local.origin = glm::vec3(inst.to_object * glm::vec4(ray.origin, 1.f));
        local.dir = glm::vec3(inst.to_object * glm::vec4(ray.dir, 0.f));
        const Hit h = drtest::brute_closest(m, local);
        if (h.found() && closer(h.t, i, h.prim, best)) best = {h.t, i, h.prim, h.u, h.v};
    }
    return best;
}

const char* kBlurScene =
    "frames = { count = 6, fps = 24 }\n"
    "camera = { from = [0, 1.2, 3.4], at = [0, 0.4, 0], shutter = [-0.5, 0.5], motion_steps = 3 }\n"
    "[[lights]]\ntype = \"direct\"\ndirection = [1, 2, 1]\n"
    "[[lights]]\ntype = \"point\"\nposition = [-1.5, 3, 2]\nintensity = 8\n"
    "[[meshes]]\nname = \"ball\"\nicosphere = { level = 3 }\ncolor = [0.8, 0.5, 0.3]\n"
    "deform = [{ type = \"explode\", speed = 1.5, spin = 6, start = 0.05, gravity = 0.8, seed = 3 "
    "}]\n"
    "[[instances]]\nmesh = \"ball\"\ntranslate = [0, 0.6, 0]\n"
    "[[instances]]\nmesh = \"ball\"\ntranslate = [0.9, 0.5, -0.8]\nscale = 0.5\n"
    "[[meshes]]\nname = \"ground\"\nbox = [6, 0.05, 6]\n";

Image render_seq(Sequence& seq, int frame, int samples, const std::string& policy,
                 RenderCounters* counters_out = nullptr, std::vector<float>* cost = nullptr) {
    update_scene(seq.scene, frame, seq.settings.time_of(frame), RebuildPolicy::parse(policy),
                 seq.settings.build);
    RenderCounters counters;
    Image img = render_frame(seq.scene, {48, 36, samples, uint32_t(frame)}, counters, cost);
    if (counters_out) *counters_out = counters;
    return img;
}

}  // namespace

TEST_CASE("a triangle sweeping across pixels covers each in the shutter's analytic fraction",
          "[motion_blur]") {
    constexpr int W = 24, H = 8, kSamples = 400;
    // The pixel row at y = H / 2 sees the plane z = 0 at world x = 5 * half_w * (2 X / W - 1)
    // for image x X: the rays meet the plane at a distance linear in their unnormalised direction.
    const double half_w = std::tan(glm::radians(40.0) / 2) * double(W) / double(H);
    const double pixel_w = 5 * half_w * 2 / W;
    for (int steps : {2, 3, 5}) {
        INFO(steps << " steps");
        const float speed = float(6 * pixel_w);  // the edge crosses six pixels over the shutter
        Scene s = sweep_scene(speed, steps);
        update_scene(s, 0, 0.f, RebuildPolicy::parse("refit"), BuildOptions{});
        REQUIRE(s.meshes[0].blurred());
        RenderCounters counters;
        const Image img = render_frame(s, {W, H, kSamples, 0}, counters);
        int partial = 0;
        for (int x = 0; x < W; ++x) {
            const double xa = 5 * half_w * (2.0 * x / W - 1);
            // Covered where xa + u * pixel_w < speed * time, u and time uniform over [0, 1).
            const double p =
                std::clamp(clamped_line_integral(-xa / pixel_w, double(speed) / pixel_w), 0.0, 1.0);
            const double got = img.rgb[(size_t(H / 2) * W + size_t(x)) * 3];
            // Stratified samples spread no worse than independent ones: the count of n samples
            // is within four binomial standard deviations of n p but for odds below 1e-4 per
            // pixel, fixed once by the fixed seed; rounding of the edge's position, far below a
            // sample's share, adds 1 / n.
            const double bound = 4 * std::sqrt(p * (1 - p) / kSamples) + 1.0 / kSamples;
            INFO("pixel " << x << ": analytic " << p << ", rendered " << got);
            CHECK(std::abs(got - p) <= bound);
            partial += p > 0.05 && p < 0.95;
        }
        CHECK(partial >= 4);
    }
}

TEST_CASE("blurred rays hit what every triangle moved to their time hits", "[motion_blur]") {
    drtest::TempDir dir;
    Sequence seq = load_sequence(dir.write("blur.toml", kBlurScene));
    const SimdIsa chosen = trace_isa();
    for (int frame : {1, 4}) {
        update_scene(seq.scene, frame, seq.settings.time_of(frame), RebuildPolicy::parse("refit"),
                     seq.settings.build);
        REQUIRE(seq.scene.meshes[0].blurred());
        REQUIRE(!seq.scene.meshes[1].blurred());
        const Camera cam(seq.scene.camera, 40, 30);
        for (SimdIsa isa : kSimdIsas) {
            if (!cpu_supports(isa)) continue;
            set_trace_isa(isa);
            INFO("frame " << frame << ", " << to_string(isa));
            size_t differ = 0, hits = 0, shadow_differ = 0, at_steps = 0;
            for (int y = 0; y < 30; ++y)
                for (int x0 = 0; x0 < 40; x0 += 8) {
                    Ray rays[8];
                    float times[8];
                    for (int i = 0; i < 8; ++i) {
                        const uint32_t x = uint32_t(x0 + i);
                        rays[i] = cam.ray(float(x) + 0.5f, float(y) + 0.5f);
                        // Every fourth ray exactly at a step (0, 1/2, 1), the rest anywhere.
                        times[i] = (x + uint32_t(y)) % 4 == 0
                                       ? float((x / 4 + uint32_t(y)) % 3) / 2
                                       : sample_time(x, uint32_t(y), 7, 0, 1);
                        at_steps += (x + uint32_t(y)) % 4 == 0;
                    }
                    SceneHit got[8];
                    TraceCounters work[8];
                    trace_scene_packet(seq.scene, rays, 8, got, work, nullptr, nullptr, times);
                    Ray shadow[8];
                    bool blocked[8];
                    for (int i = 0; i < 8; ++i) {
                        const SceneHit want = brute_scene(seq.scene, rays[i], times[i]);
                        hits += want.found();
                        const bool same =
                            got[i].found() == want.found() &&
                            (!want.found() || (got[i].t == want.t && got[i].inst == want.inst &&
                                               got[i].prim == want.prim));
                        differ += !same;
                        TraceCounters one;
                        const SceneHit single =
                            trace_scene(seq.scene, rays[i], one, nullptr, nullptr, times[i]);
                        differ += single.prim != want.prim || single.inst != want.inst;
                        // A shadow ray from a point above the hit (or far along a miss) up to
                        // the point light, at the same time.
                        const float t = want.found() ? want.t * 0.999f : 4.f;
                        shadow[i].origin = rays[i].origin + t * rays[i].dir;
                        const glm::vec3 to = seq.scene.lights[1].position - shadow[i].origin;
                        shadow[i].dir = glm::normalize(to);
                        shadow[i].tmax = glm::length(to);
                    }
                    occluded_packet(seq.scene, shadow, 8, blocked, work, nullptr, nullptr, times);
                    for (int i = 0; i < 8; ++i) {
                        const SceneHit b = brute_scene(seq.scene, shadow[i], times[i]);
                        shadow_differ += blocked[i] != b.found();
                        TraceCounters one;
                        shadow_differ += occluded(seq.scene, shadow[i], one, nullptr, nullptr,
                                                  times[i]) != b.found();
                    }
                }
            CHECK(differ == 0);
            CHECK(shadow_differ == 0);
            CHECK(hits > 200);
            CHECK(at_steps > 100);
        }
    }
    set_trace_isa(chosen);
}

TEST_CASE("a zero-length shutter renders the bytes of a sharp frame", "[motion_blur]") {
    drtest::TempDir dir;
    const std::string scene =
        std::string(kBlurScene).substr(std::string(kBlurScene).find("[[lights]]"));
    Sequence sharp =
        load_sequence(dir.write("sharp.toml", "camera = { from = [0, 1.2, 3.4] }\n" + scene));
    Sequence zero = load_sequence(dir.write(
        "zero.toml",
        "camera = { from = [0, 1.2, 3.4], shutter = [0.3, 0.3], motion_steps = 7 }\n" + scene));
    for (int frame : {0, 2, 3}) {
        INFO("frame " << frame);
        RenderCounters ca, cb;
        const Image a = render_seq(sharp, frame, 4, "volume:1.5", &ca);
        const Image b = render_seq(zero, frame, 4, "volume:1.5", &cb);
        CHECK(!zero.scene.meshes[0].blurred());
        CHECK(a.rgb == b.rgb);
        CHECK(ca.work() == cb.work());
    }
}

TEST_CASE("a blurred mesh that holds still over the shutter renders the bytes of a sharp frame",
          "[motion_blur]") {
    // A wave of speed 0 is animated but the same at every time: the blurred path then puts every
    // vertex and normal where the sharp path does, and every hit is the same.
    drtest::TempDir dir;
    const std::string scene =
        "[[lights]]\ntype = \"direct\"\ndirection = [1, 2, 1]\n"
        "[[meshes]]\nname = \"ball\"\nicosphere = { level = 3 }\n"
        "deform = [{ type = \"wave\", amplitude = 0.15, wavelength = 0.8, speed = 0 }]\n"
        "[[meshes]]\nname = \"ground\"\nbox = [6, 0.05, 6]\n"
        "[[instances]]\nmesh = \"ground\"\ntranslate = [0, -1.1, 0]\n";
    for (const char* normals : {"smooth", "face"}) {
        INFO("normals " << normals);
        const std::string mesh_normals = std::string("normals = \"") + normals + "\"\n";
        const std::string ball = scene.substr(0, scene.find("[[meshes]]\nname = \"ground\""));
        const std::string rest = scene.substr(ball.size());
        Sequence sharp = load_sequence(dir.write("sharp.toml", ball + mesh_normals + rest));
        Sequence blur = load_sequence(dir.write(
            "blur.toml",
            "camera = { shutter = [-0.5, 0.5], motion_steps = 4 }\n" + ball + mesh_normals + rest));
        const Image a = render_seq(sharp, 1, 3, "refit");
        const Image b = render_seq(blur, 1, 3, "refit");
        REQUIRE(blur.scene.meshes[0].blurred());
        CHECK(a.rgb == b.rgb);
    }
}

TEST_CASE("blurred frames do not depend on the policy, the thread count, the ISA or the split",
          "[motion_blur]") {
    drtest::TempDir dir;
    const std::string path = dir.write("blur.toml", kBlurScene);
    const SimdIsa chosen = trace_isa();
    Sequence ref_seq = load_sequence(path);
    std::vector<Image> ref;
    for (int f = 0; f < 6; ++f) ref.push_back(render_seq(ref_seq, f, 2, "refit"));
    // The blur changes the picture: the sharp frame differs.
    {
        Sequence sharp = load_sequence(path);
        sharp.scene.shutter = Shutter{};
        CHECK(render_seq(sharp, 3, 2, "refit").rgb != ref[3].rgb);
    }
    for (const char* policy : {"rebuild", "every:2", "volume:1.2", "sah:1.1", "auto", "rotate",
                               "partial:1.2", "temporal:3", "refit@lbvh", "rebuild@midpoint"}) {
        for (SimdIsa isa : kSimdIsas) {
            if (!cpu_supports(isa)) continue;
            for (int threads : {1, 2}) {
                INFO(policy << ", " << to_string(isa) << ", " << threads << " threads");
                set_trace_isa(isa);
                tbb::global_control gc(tbb::global_control::max_allowed_parallelism,
                                       size_t(threads));
                Sequence seq = load_sequence(path);
                // A split at frame 3: the second chunk's process starts there.
                const int first = threads == 1 ? 0 : 3;
                for (int f = first; f < 6; ++f)
                    CHECK(render_seq(seq, f, 2, policy).rgb == ref[size_t(f)].rgb);
            }
        }
    }
    set_trace_isa(chosen);
}

TEST_CASE("blurred rays' work is counted in the stats, per mesh and in the cost AOV",
          "[motion_blur]") {
    drtest::TempDir dir;
    Sequence seq = load_sequence(dir.write("blur.toml", kBlurScene));
    RenderCounters c;
    std::vector<float> cost;
    render_seq(seq, 2, 3, "refit", &c, &cost);
    CHECK(c.primary_rays == uint64_t(48 * 36 * 3));
    CHECK(c.shadow_rays > 0);
    CHECK(c.mesh_work[0] > 0);  // the blurred ball's motion tree
    CHECK(c.mesh_work[1] > 0);  // the sharp ground's tree
    double summed = 0;
    for (float v : cost) summed += double(v) * 3;
    CHECK(summed == Approx(double(c.work())).epsilon(1e-6));
}

TEST_CASE("a shutter over a mesh sequence, and bad --shutter flags, are one-line errors",
          "[motion_blur]") {
    drtest::TempDir dir;
    for (int f = 0; f < 2; ++f)
        dir.write("tri.000" + std::to_string(f) + ".obj",
                  "v 0 0 0\nv 1 0 0\nv 0 " + std::to_string(1 + f) + " 0\nf 1 2 3\n");
    const std::string seq =
        dir.write("seq.toml",
                  "frames = { count = 2 }\ncamera = { shutter = [-0.25, 0.25] }\n"
                  "[[meshes]]\nname = \"tri\"\nsequence = \"tri.####.obj\"\n");
    const std::string e = load_error(seq);
    CHECK(e.find(seq + ":2:") == 0);
    CHECK(e.find("camera.shutter: motion blur needs deformers") != std::string::npos);
    CHECK(e.find("'tri' is a mesh sequence") != std::string::npos);
    const std::string ball = dir.write("ball.toml", std::string(kBall));
    for (const char* bad : {"0.5,0.25", "0.5", "a,b", "-3,0", "0,0.5x"}) {
        INFO(bad);
        const drtest::CliResult r = drtest::run_deformray(
            dir, "render " + drtest::sq(ball) + " -q --resolution 8x8 -o " +
                     drtest::sq(dir.file("f.####.png")) + " --shutter=" + drtest::sq(bad));
        CHECK(r.code == 2);
        CHECK(r.err.find("--shutter") != std::string::npos);
        CHECK(drtest::count_lines(r.err) == 1);
    }
    const drtest::CliResult steps =
        drtest::run_deformray(dir, "render " + drtest::sq(ball) + " -q --motion-steps 1 -o " +
                                       drtest::sq(dir.file("f.####.png")));
    CHECK(steps.code == 2);
    CHECK(steps.err.find("--motion-steps") != std::string::npos);
    // A blurred render through the CLI writes its frame.
    const drtest::CliResult ok =
        drtest::run_deformray(dir, "render " + drtest::sq(ball) +
                                       " -q --resolution 16x12 --samples 2 --shutter=-0.5,0.5 "
                                       "--motion-steps 3 -o " +
                                       drtest::sq(dir.file("f.####.png")));
    CHECK(ok.code == 0);
    CHECK(drtest::fs::exists(dir.file("f.0000.png")));
}

TEST_CASE("the CLI renders a blurred sequence to the same files split, threaded or by ISA",
          "[motion_blur]") {
    drtest::TempDir dir;
    const std::string seq = drtest::sq(dir.write("blur.toml", kBlurScene));
    const std::string flags = " -q --resolution 40x30 --samples 2 --frames 0:3";
    // sweep hashes every frame of every policy and exits 3 if two differ.
    const drtest::CliResult sweep = drtest::run_deformray(
        dir, "sweep " + seq +
                 " -q --resolution 40x30 --samples 2 --frames 0:3 "
                 "--policies refit,rebuild,auto,rotate,partial:1.2,temporal:2 -o " +
                 drtest::sq(dir.file("sweep")));
    CHECK(sweep.code == 0);
    INFO(sweep.err);
    auto render = [&](const std::string& name, const std::string& extra) {
        const drtest::CliResult r =
            drtest::run_deformray(dir, "render " + seq + flags + " -o " +
                                           drtest::sq(dir.file(name + ".####.png")) + extra);
        CHECK(r.code == 0);
        INFO(r.err);
    };
    render("whole", "");
    render("split", " --chunk 0/2");
    render("split", " --chunk 1/2");
    render("one", " --threads 1");
    render("sse2", " --simd sse2");
    for (int f = 0; f < 4; ++f) {
        const std::string n = ".000" + std::to_string(f) + ".png";
        const std::string whole = drtest::read_text(dir.file("whole" + n));
        REQUIRE(!whole.empty());
        CHECK(drtest::read_text(dir.file("split" + n)) == whole);
        CHECK(drtest::read_text(dir.file("one" + n)) == whole);
        CHECK(drtest::read_text(dir.file("sse2" + n)) == whole);
    }
}
