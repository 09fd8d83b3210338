// `deformray-bench embree --blur`: motion blur (issue #31) on W1 and explode, deformray's tree over
// time against Embree's motion blur. The frame is exposed over a half-frame shutter: the mesh is
// posed at frame F - 0.25 and F + 0.25 (two time steps, each vertex moving linearly between
// them), every primary ray gets its own time in [0, 1) hashed from its pixel, and its shadow ray
// the same time. Embree gets the two poses as the vertex buffers of time steps 0 and 1
// (rtcSetGeometryTimeStepCount(g, 2)) and the times as RTCRay::time.
#include <embree3/rtcore.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "base/stopwatch.h"
#include "blur_bench.h"
#include "bvh/mesh_bvh.h"
#include "trace/motion_trace_tree.h"
#include "trace/trace.h"
#include "workload.h"

namespace dr::bench {

namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr int kRow = 8;  // rays per call: a row's eight pixels

// The comparison's camera (embree_bench.cpp): at bbox centre + (0, 0.2 diag, 1.5 diag), looking
// down -z, tan(half fov) = 0.4.
struct View {
    glm::vec3 eye;
    int res;
    glm::vec3 sun = glm::normalize(glm::vec3(2, 1, 1));
    float offset;
    View(const Workload& w, int resolution)
        : eye(w.rest_box.center() + glm::vec3(0, 0.2f * w.diag, 1.5f * w.diag)),
          res(resolution),
          offset(1e-4f * w.diag) {}
    glm::vec3 dir(int x, int y) const {
        const float sx = (2.f * (float(x) + .5f) / float(res) - 1.f) * 0.4f;
        const float sy = (1.f - 2.f * (float(y) + .5f) / float(res)) * 0.4f;
        return glm::normalize(glm::vec3(sx, sy, -1.f));
    }
    // The pixel's time in [0, 1): a hash of the pixel (splitmix64's finaliser).
    static float time(uint32_t pixel) {
        uint64_t z = uint64_t(pixel) * 0x9e3779b97f4a7c15ull + 0x31;
        z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
        z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
        z ^= z >> 31;
        return float(z >> 40) * 0x1p-24f;
    }
    // The shadow ray's origin: the hit moved off the surface along its normal, on the side the
    // primary ray came from.
    glm::vec3 shadow_origin(const glm::vec3& d, float t, glm::vec3 ng) const {
        const float len = glm::length(ng);
        ng = len > 0 ? ng / len : glm::vec3(0);
        if (glm::dot(ng, d) > 0) ng = -ng;
        return eye + t * d + offset * ng;
    }
};

struct Pixels {
    std::vector<uint32_t> prim;
    std::vector<uint8_t> shadowed;
    explicit Pixels(int res) : prim(size_t(res) * res), shadowed(size_t(res) * res) {}
};

struct PassMs {
    double primary = 0, shadow = 0;
    uint64_t shadow_rays = 0;
};

// A row's pixels [x, x + n) of row y: directions and times.
void row_rays(const View& v, int x, int y, int n, Ray* rays, float* times) {
    for (int i = 0; i < n; ++i) {
        rays[i] = Ray{};
        rays[i].origin = v.eye;
        rays[i].dir = v.dir(x + i, y);
        times[i] = View::time(uint32_t(y * v.res + x + i));
    }
}

// One frame through `trace(rays, times, n, hits t, normals, prims)` and
// `occlude(rays, times, n, blocked)`, rows in parallel; times the two passes.
template <class Closest, class Occlude>
PassMs frame_pass(const View& v, Pixels& px, Closest&& closest, Occlude&& occlude) {
    const int res = v.res;
    std::vector<float> hit_t(size_t(res) * res);
    std::vector<glm::vec3> hit_ng(size_t(res) * res);
    PassMs ms;
    Stopwatch clock;
    tbb::parallel_for(tbb::blocked_range<int>(0, res), [&](const tbb::blocked_range<int>& r) {
        Ray rays[kRow];
        float times[kRow];
        for (int y = r.begin(); y < r.end(); ++y)
            for (int x = 0; x < res; x += kRow) {
                const int n = std::min(kRow, res - x);
                row_rays(v, x, y, n, rays, times);
                const size_t at = size_t(y) * res + x;
                closest(rays, times, n, &hit_t[at], &hit_ng[at], &px.prim[at]);
            }
    });
    ms.primary = clock.ms();
    std::vector<uint64_t> counts(size_t(res), 0);
    clock = Stopwatch();
    tbb::parallel_for(tbb::blocked_range<int>(0, res), [&](const tbb::blocked_range<int>& r) {
        Ray rays[kRow];
        float times[kRow];
        bool blocked[kRow];
        size_t where[kRow];
        for (int y = r.begin(); y < r.end(); ++y) {
            int n = 0;
            auto flush = [&] {
                occlude(rays, times, n, blocked);
                for (int i = 0; i < n; ++i) px.shadowed[where[i]] = blocked[i];
                counts[size_t(y)] += uint64_t(n);
                n = 0;
            };
            for (int x = 0; x < res; ++x) {
                const size_t at = size_t(y) * res + x;
                px.shadowed[at] = 0;
                if (px.prim[at] == kNoHit) continue;
                const glm::vec3 d = v.dir(x, y);
                rays[n] = Ray{};
                rays[n].origin = v.shadow_origin(d, hit_t[at], hit_ng[at]);
                rays[n].dir = v.sun;
                times[n] = View::time(uint32_t(at));
                where[n++] = at;
                if (n == kRow) flush();
            }
            if (n > 0) flush();
        }
    });
    ms.shadow = clock.ms();
    for (uint64_t c : counts) ms.shadow_rays += c;
    return ms;
}

RTCRayHit embree_ray_hit(const Ray& r, float time) {
    RTCRayHit rh;
    rh.ray.org_x = r.origin.x;
    rh.ray.org_y = r.origin.y;
    rh.ray.org_z = r.origin.z;
    rh.ray.tnear = r.tmin;
    rh.ray.dir_x = r.dir.x;
    rh.ray.dir_y = r.dir.y;
    rh.ray.dir_z = r.dir.z;
    rh.ray.time = time;
    rh.ray.tfar = r.tmax;
    rh.ray.mask = ~0u;
    rh.ray.id = 0;
    rh.ray.flags = 0;
    rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
    rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
    rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
    return rh;
}

// Embree's scene of the two poses as two time steps (MEDIUM build, its default).
class EmbreeBlur {
  public:
    EmbreeBlur(RTCDevice device, const MotionMesh& m) {
        indices_.resize(3 * m.indices.size() + 4);  // Embree may read 16 bytes past the end
        std::memcpy(indices_.data(), m.indices.data(), m.indices.size() * sizeof(glm::uvec3));
        for (int s = 0; s < 2; ++s) {
            // Embree reads vertex buffers 16 bytes at a time: one vertex more.
            steps_[s] = m.positions[size_t(s)];
            steps_[s].push_back(glm::vec3(0));
        }
        vertices_ = m.positions[0].size();
        device_ = device;
    }
    ~EmbreeBlur() { release(); }
    EmbreeBlur(const EmbreeBlur&) = delete;
    EmbreeBlur& operator=(const EmbreeBlur&) = delete;
    // A new scene, built (the commit is timed).
    double build() {
        release();
        scene_ = rtcNewScene(device_);
        RTCGeometry g = rtcNewGeometry(device_, RTC_GEOMETRY_TYPE_TRIANGLE);
        rtcSetGeometryTimeStepCount(g, 2);
        for (unsigned s = 0; s < 2; ++s)
            rtcSetSharedGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, s, RTC_FORMAT_FLOAT3,
                                       steps_[s].data(), 0, sizeof(glm::vec3), vertices_);
        rtcSetSharedGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, indices_.data(),
                                   0, 3 * sizeof(uint32_t), (indices_.size() - 4) / 3);
        rtcCommitGeometry(g);
        rtcAttachGeometry(scene_, g);
        rtcReleaseGeometry(g);
        Stopwatch clock;
        rtcCommitScene(scene_);
        const double ms = clock.ms();
        if (rtcGetDeviceError(device_) != RTC_ERROR_NONE)
            throw std::runtime_error("Embree: building the motion-blur scene failed");
        return ms;
    }
    void closest(const Ray* rays, const float* times, int n, float* t, glm::vec3* ng,
                 uint32_t* prim) const {
        RTCIntersectContext context;
        rtcInitIntersectContext(&context);
        for (int i = 0; i < n; ++i) {
            RTCRayHit rh = embree_ray_hit(rays[i], times[i]);
            rtcIntersect1(scene_, &context, &rh);
            const bool hit = rh.hit.geomID != RTC_INVALID_GEOMETRY_ID;
            prim[i] = hit ? rh.hit.primID : kNoHit;
            t[i] = hit ? rh.ray.tfar : kInf;
            ng[i] = {rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z};
        }
    }
    void occlude(const Ray* rays, const float* times, int n, bool* blocked) const {
        RTCIntersectContext context;
        rtcInitIntersectContext(&context);
        for (int i = 0; i < n; ++i) {
            RTCRay r = embree_ray_hit(rays[i], times[i]).ray;
            rtcOccluded1(scene_, &context, &r);
            blocked[i] = r.tfar == -kInf;
        }
    }

    // rtcIntersect8 and rtcOccluded8 over a call's rays, lanes past n invalid.
    void closest8(const Ray* rays, const float* times, int n, float* t, glm::vec3* ng,
                  uint32_t* prim) const {
        alignas(32) RTCRayHit8 rh;
        alignas(32) int valid[8];
        fill8(rh.ray, rays, times, n, valid);
        for (int i = 0; i < 8; ++i) {
            rh.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
            rh.hit.primID[i] = RTC_INVALID_GEOMETRY_ID;
            rh.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
        }
        RTCIntersectContext context;
        rtcInitIntersectContext(&context);
        rtcIntersect8(valid, scene_, &context, &rh);
        for (int i = 0; i < n; ++i) {
            const bool hit = rh.hit.geomID[i] != RTC_INVALID_GEOMETRY_ID;
            prim[i] = hit ? rh.hit.primID[i] : kNoHit;
            t[i] = hit ? rh.ray.tfar[i] : kInf;
            ng[i] = {rh.hit.Ng_x[i], rh.hit.Ng_y[i], rh.hit.Ng_z[i]};
        }
    }
    void occlude8(const Ray* rays, const float* times, int n, bool* blocked) const {
        alignas(32) RTCRay8 r;
        alignas(32) int valid[8];
        fill8(r, rays, times, n, valid);
        RTCIntersectContext context;
        rtcInitIntersectContext(&context);
        rtcOccluded8(valid, scene_, &context, &r);
        for (int i = 0; i < n; ++i) blocked[i] = r.tfar[i] == -kInf;
    }

  private:
    static void fill8(RTCRay8& r, const Ray* rays, const float* times, int n, int* valid) {
        for (int i = 0; i < 8; ++i) {
            const Ray& q = rays[i < n ? i : 0];
            valid[i] = i < n ? -1 : 0;
            r.org_x[i] = q.origin.x;
            r.org_y[i] = q.origin.y;
            r.org_z[i] = q.origin.z;
            r.tnear[i] = q.tmin;
            r.dir_x[i] = q.dir.x;
            r.dir_y[i] = q.dir.y;
            r.dir_z[i] = q.dir.z;
            r.time[i] = times[i < n ? i : 0];
            r.tfar[i] = q.tmax;
            r.mask[i] = ~0u;
            r.id[i] = 0;
            r.flags[i] = 0;
        }
    }
    void release() {
        if (scene_) rtcReleaseScene(scene_);
        scene_ = nullptr;
    }
    RTCDevice device_ = nullptr;
    RTCScene scene_ = nullptr;
    std::vector<uint32_t> indices_;
    std::vector<glm::vec3> steps_[2];
    size_t vertices_ = 0;
};

double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : v[v.size() / 2];
}

struct Figures {
    std::vector<double> primary, shadow, build, refit;
    uint64_t shadow_rays = 0;
};

double mrays(double rays, double ms) {
    return ms > 0 ? rays / (ms * 1e3) : 0.0;
}

// The fraction of pixels on which both engines agree (hit or miss, then shadowed or not).
double agreement(const Pixels& a, const Pixels& b) {
    size_t same = 0;
    for (size_t i = 0; i < a.prim.size(); ++i)
        same += (a.prim[i] == kNoHit) == (b.prim[i] == kNoHit) && a.shadowed[i] == b.shadowed[i];
    return double(same) / double(a.prim.size());
}

void print_row(const char* label, double dr, double em, const char* target) {
    std::printf("  %-38s %10.2f %10.2f %8.2fx  %s\n", label, dr, em, em > 0 ? dr / em : 0.0,
                target);
}

void run_blur_workload(const EmbreeArgs& a, RTCDevice device, const std::string& name) {
    Workload w = make_workload(name, a.mesh, a.subdiv);
    const int frame = a.frames / 2;
    const size_t vertices = w.mesh.vertex_count();
    MotionMesh m;
    m.indices = w.mesh.indices;
    for (float dt : {-0.25f, 0.25f}) {
        w.pose_at(float(frame) + dt, a.frames);
        m.positions.emplace_back(w.mesh.current.begin(), w.mesh.current.begin() + long(vertices));
    }
    // The sharp frame, for the 1-step refit and the sharp throughput beside the blurred one.
    w.pose(frame, a.frames);
    TriangleMesh sharp;
    sharp.indices = w.mesh.indices;
    sharp.rest = w.mesh.rest;
    sharp.current.assign(w.mesh.current.begin(), w.mesh.current.begin() + long(vertices));
    const View v(w, a.resolution);
    const double rays = double(a.resolution) * a.resolution;
    std::printf(
        "\nblur workload %s: %s\n  %zu triangles; frame %d of %d posed at %.2f and %.2f (2 time "
        "steps, shutter [-0.25, 0.25] frames); %dx%d primary rays at a time per pixel + 1 shadow "
        "ray per hit at its time\n",
        w.name.c_str(), w.description.c_str(), m.indices.size(), frame, a.frames, frame - 0.25,
        frame + 0.25, a.resolution, a.resolution);
    std::fflush(stdout);

    Bvh bvh, sharp_bvh;
    MotionTraceTree tree;
    MeshTraceTree sharp_tree;
    BuildWorkspace ws, sharp_ws;
    EmbreeBlur em(device, m);
    Figures dr, emf, sh;
    Pixels dr_px(a.resolution), em_px(a.resolution), sh_px(a.resolution);
    auto dr_closest = [&](const Ray* r, const float* t, int n, float* ht, glm::vec3* ng,
                          uint32_t* prim) {
        Hit hits[kRow];
        TraceCounters c;
        trace_closest_packet_at(tree, r, t, n, hits, c, ng);
        for (int i = 0; i < n; ++i) ht[i] = hits[i].t, prim[i] = hits[i].prim;
    };
    auto dr_occlude = [&](const Ray* r, const float* t, int n, bool* blocked) {
        TraceCounters c;
        trace_any_packet_at(tree, r, t, n, blocked, c);
    };
    auto sharp_closest = [&](const Ray* r, const float*, int n, float* ht, glm::vec3* ng,
                             uint32_t* prim) {
        Hit hits[kRow];
        TraceCounters c;
        trace_closest_packet(sharp_tree, r, n, hits, c, ng);
        for (int i = 0; i < n; ++i) ht[i] = hits[i].t, prim[i] = hits[i].prim;
    };
    auto sharp_occlude = [&](const Ray* r, const float*, int n, bool* blocked) {
        TraceCounters c;
        OccluderCache cache;
        trace_any_packet(sharp_tree, r, n, blocked, c, a.occluder_cache ? &cache : nullptr);
    };
    auto em_closest = [&](const Ray* r, const float* t, int n, float* ht, glm::vec3* ng,
                          uint32_t* prim) { em.closest(r, t, n, ht, ng, prim); };
    auto em_occlude = [&](const Ray* r, const float* t, int n, bool* blocked) {
        em.occlude(r, t, n, blocked);
    };
    auto em8_closest = [&](const Ray* r, const float* t, int n, float* ht, glm::vec3* ng,
                           uint32_t* prim) { em.closest8(r, t, n, ht, ng, prim); };
    auto em8_occlude = [&](const Ray* r, const float* t, int n, bool* blocked) {
        em.occlude8(r, t, n, blocked);
    };
    Figures em8;
    Pixels em8_px(a.resolution);
    auto record = [&](Figures& f, const PassMs& p) {
        f.primary.push_back(p.primary);
        f.shadow.push_back(p.shadow);
        f.shadow_rays = p.shadow_rays;
    };
    for (int run = 0; run < a.runs; ++run) {
        Stopwatch clock;
        build_motion_tree(bvh, tree, m, a.options, ws);
        dr.build.push_back(clock.ms());
        clock = Stopwatch();
        refit_motion_tree(bvh, tree, m);
        dr.refit.push_back(clock.ms());
        clock = Stopwatch();
        rebuild_mesh_tree(sharp_bvh, sharp_tree, sharp, a.options, sharp_ws);
        sh.build.push_back(clock.ms());
        clock = Stopwatch();
        refit_mesh_tree(sharp_bvh, sharp_tree, sharp);
        sh.refit.push_back(clock.ms());
        emf.build.push_back(em.build());
        for (int k = 0; k < a.trace_repeats; ++k) {
            record(dr, frame_pass(v, dr_px, dr_closest, dr_occlude));
            record(sh, frame_pass(v, sh_px, sharp_closest, sharp_occlude));
            record(emf, frame_pass(v, em_px, em_closest, em_occlude));
            record(em8, frame_pass(v, em8_px, em8_closest, em8_occlude));
        }
    }
    const double drp = mrays(rays, median(dr.primary)), emp = mrays(rays, median(emf.primary));
    const double drs = mrays(double(dr.shadow_rays), median(dr.shadow));
    const double ems = mrays(double(emf.shadow_rays), median(emf.shadow));
    std::printf("  %-38s %10s %10s %9s  %s\n", "(median of runs)", "deformray", "Embree", "ratio",
                "target");
    print_row("primary Mrays/s, blurred", drp, emp, ">= 1.0x (Embree: single rays)");
    print_row("shadow Mrays/s, blurred", drs, ems, ">= 1.0x (Embree: single rays)");
    const double em8p = mrays(rays, median(em8.primary));
    const double em8s = mrays(double(em8.shadow_rays), median(em8.shadow));
    print_row("primary Mrays/s, Embree packets of 8", drp, em8p, "");
    print_row("shadow Mrays/s, Embree packets of 8", drs, em8s, "");
    print_row("build ms, 2 steps", median(dr.build), median(emf.build), "");
    std::printf("  %-38s %10.2f %10.2f %8.2fx  %s\n", "refit ms: 2 steps | 1 step",
                median(dr.refit), median(sh.refit), median(dr.refit) / median(sh.refit),
                "<= 2.2x (2-step / 1-step)");
    const double shp = mrays(rays, median(sh.primary));
    const double shs = mrays(double(sh.shadow_rays), median(sh.shadow));
    std::printf("  %-38s %10.2f %10.2f %8.2fx  %s\n", "sharp primary Mrays/s | blurred", shp, drp,
                drp / shp, "(deformray: blurred / sharp)");
    std::printf("  %-38s %10.2f %10.2f %8.2fx\n", "sharp shadow Mrays/s | blurred", shs, drs,
                drs / shs);
    std::printf(
        "  hit/miss and shadow agreement, deformray vs Embree (blurred): %.3f%%; Embree's "
        "packets vs its single rays: %.3f%%\n",
        100.0 * agreement(dr_px, em_px), 100.0 * agreement(em8_px, em_px));
    std::fflush(stdout);
}

}  // namespace

int run_blur_bench(const EmbreeArgs& a, const std::string& embree_isa,
                   const std::vector<std::string>& workloads) {
    std::string config = a.threads > 0 ? "threads=" + std::to_string(a.threads) : "";
    if (!embree_isa.empty()) config += (config.empty() ? "isa=" : ",isa=") + embree_isa;
    RTCDevice device = rtcNewDevice(config.c_str());
    if (!device) throw std::runtime_error("rtcNewDevice(\"" + config + "\") failed");
    std::printf(
        "deformray-bench embree --blur: Embree %s (isa %s), deformray %s; rays at their own times "
        "(deformray walks them one by one); median of %d runs x %d passes\n",
        RTC_VERSION_STRING, embree_isa.empty() ? "auto" : embree_isa.c_str(),
        to_string(trace_isa()), a.runs, a.trace_repeats);
    for (const std::string& n : workloads) run_blur_workload(a, device, n);
    rtcReleaseDevice(device);
    return 0;
}

}  // namespace dr::bench
