// `deformray-bench embree`: deformray against Embree 3 on the same deforming mesh, in the same
// run. Per workload and engine, every rebuild policy renders the whole F-frame sequence --runs
// times (the runs of the engines and policies interleaved, so that machine noise hits all of them
// alike); a frame is the tree update (build or refit), one primary ray per pixel and one shadow
// ray per hit, each pass parallel over image rows (or rows of tiles) with tbb::parallel_for.
// Embree runs under every mode of --embree-modes (EmbreeMode: its ray API and its tree), each an
// engine of its own. Figures are medians over the runs; ratios are deformray / Embree: the first
// table against Embree's single rays, the second against each figure's best mode. It asserts one
// thing: that Embree's packets find what its single rays find on the same tree (exit status 3).
// Before each workload's runs, each engine's peak memory per triangle is measured in a child
// process of its own (memory.h; exit status 4 if a child fails).
#include "embree_bench.h"

#include <embree3/rtcore.h>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <span>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "base/stopwatch.h"
#include "blur_bench.h"
#include "bvh/mesh_bvh.h"
#include "bvh/metrics.h"
#include "memory.h"
#include "policy/maintained_tree.h"
#include "policy/policy.h"
#include "trace/simd_isa.h"
#include "trace/trace.h"
#include "workload.h"

namespace dr::bench {

namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();

// At bbox centre + (0, 0.2 diag, 1.5 diag), looking down -z, tan(half fov) = 0.4 on both axes.
struct Camera {
    glm::vec3 eye;
    int res;
    static constexpr float kTanHalf = 0.4f;

    Camera(const Workload& w, int resolution)
        : eye(w.rest_box.center() + glm::vec3(0, 0.2f * w.diag, 1.5f * w.diag)), res(resolution) {}
    glm::vec3 dir(int x, int y) const {
        const float sx = (2.f * (float(x) + .5f) / float(res) - 1.f) * kTanHalf;
        const float sy = (1.f - 2.f * (float(y) + .5f) / float(res)) * kTanHalf;
        return glm::normalize(glm::vec3(sx, sy, -1.f));
    }
};

struct Shadow {
    glm::vec3 sun = glm::normalize(glm::vec3(2, 1, 1));
    float offset = 0;  // 1e-4 * diag, along the geometric normal (on the side the ray came from)
};

struct PixelHit {
    float t = kInf;
    uint32_t prim = kNoHit;
    // The hit triangle's geometric normal, unnormalised, as each engine's hit reports it (Embree's
    // RTCHit::Ng, deformray's trace_closest normal): the shadow ray leaves along it.
    glm::vec3 ng{0};
    bool found() const { return prim != kNoHit; }
};

// One frame's pixels: what the primary ray hit and whether its shadow ray was blocked.
struct Frame {
    std::vector<PixelHit> hits;
    std::vector<uint8_t> shadowed;
};

struct PassTimes {
    double primary_ms = 0, shadow_ms = 0;
    uint64_t shadow_rays = 0;
    TraceCounters primary_work, shadow_work;  // deformray only
};

// The pixels of one closest() call: a row's eight (Embree's single rays and 8-ray packets, and
// deformray without packets), a 4x4 square (Embree's 16-ray packets), or 8x2 (deformray's, as
// the renderer's blocks). A tile lists its pixels quad by quad, each quad `quad_w` columns wide
// and row-major: deformray's quads of 4x2 are its packets. Tiles at the image's right and bottom
// edges are clipped to it.
struct Tile {
    int w = kRaysPerPacket, h = 1, quad_w = kRaysPerPacket;
};
constexpr int kMaxLanes = 16;  // the largest tile

// The pixels of a tile clipped to w x h, in the tile's order, as offsets (i, j) from its corner.
struct TileOrder {
    int n = 0;
    int i[kMaxLanes], j[kMaxLanes];
};

TileOrder tile_order(const Tile& tile, int w, int h) {
    TileOrder o;
    for (int q = 0; q < w; q += tile.quad_w)
        for (int j = 0; j < h; ++j)
            for (int i = q; i < std::min(q + tile.quad_w, w); ++i) {
                o.i[o.n] = i;
                o.j[o.n++] = j;
            }
    return o;
}

// An engine traces rows of eight pixels unless it says otherwise, and its shadow rays a row's
// hits at a time. An engine with masked shadows (deformray's and Embree's packets) instead gets
// one call per tile, its lanes valid where the tile's pixel hit.
template <class Engine>
Tile tile_of(const Engine& engine) {
    if constexpr (requires { engine.tile(); })
        return engine.tile();
    else
        return Tile{};
}

// The shadow ray of a hit pixel leaves from the hit point, moved off the surface along the
// engine's own geometric normal, turned to the side the primary ray came from.
glm::vec3 shadow_origin(const Camera& cam, const Shadow& shadow, int x, int y, const PixelHit& h) {
    const glm::vec3 d = cam.dir(x, y);
    glm::vec3 ng = h.ng;
    const float len = glm::length(ng);
    ng = len > 0 ? ng / len : glm::vec3(0);
    if (glm::dot(ng, d) > 0) ng = -ng;
    return cam.eye + h.t * d + shadow.offset * ng;
}

// Engine: closest(origin, dirs, n, hits, counters) fills hits[0, n) for the n pixels of a tile.
template <class Engine>
void primary_pass(const Engine& engine, const Camera& cam, Frame& out, PassTimes& pt) {
    const int res = cam.res;
    const Tile tile = tile_of(engine);
    const int tile_rows = (res + tile.h - 1) / tile.h;
    tbb::enumerable_thread_specific<TraceCounters> work;
    Stopwatch clock;
    tbb::parallel_for(tbb::blocked_range<int>(0, tile_rows), [&](const tbb::blocked_range<int>& r) {
        TraceCounters& tc = work.local();
        glm::vec3 dirs[kMaxLanes];
        PixelHit lanes[kMaxLanes];
        for (int ty = r.begin(); ty < r.end(); ++ty)
            for (int x = 0; x < res; x += tile.w) {
                const int y0 = ty * tile.h;
                const int w = std::min(tile.w, res - x), h = std::min(tile.h, res - y0);
                const TileOrder o = tile_order(tile, w, h);
                for (int k = 0; k < o.n; ++k) dirs[k] = cam.dir(x + o.i[k], y0 + o.j[k]);
                // A one-row tile is a run of the row's pixels: hits go straight into place.
                PixelHit* hits = h == 1 ? &out.hits[size_t(y0) * res + x] : lanes;
                engine.closest(cam.eye, dirs, o.n, hits, tc);
                if (h == 1) continue;
                for (int k = 0; k < o.n; ++k)
                    out.hits[size_t(y0 + o.j[k]) * res + x + o.i[k]] = lanes[k];
            }
    });
    pt.primary_ms = clock.ms();
    for (const TraceCounters& tc : work) pt.primary_work += tc;
}

// occluded(origins, dir, n, blocked, counters) fills blocked[0, n) for the shadow rays of n hit
// pixels of a row, in order: a row's hits fill packets of eight whatever the pixels between.
template <class Engine>
void shadow_pass_rows(const Engine& engine, const Camera& cam, const Shadow& shadow, Frame& out,
                      PassTimes& pt) {
    const int res = cam.res;
    tbb::enumerable_thread_specific<TraceCounters> work;
    tbb::enumerable_thread_specific<uint64_t> rays(0);
    Stopwatch clock;
    tbb::parallel_for(tbb::blocked_range<int>(0, res), [&](const tbb::blocked_range<int>& r) {
        TraceCounters& tc = work.local();
        uint64_t& n = rays.local();
        glm::vec3 origins[kRaysPerPacket];
        size_t pixels[kRaysPerPacket];
        int pending = 0;
        auto flush = [&] {
            bool blocked[kRaysPerPacket];
            engine.occluded(origins, shadow.sun, pending, blocked, tc);
            for (int j = 0; j < pending; ++j) out.shadowed[pixels[j]] = blocked[j];
            n += uint64_t(pending);
            pending = 0;
        };
        for (int y = r.begin(); y < r.end(); ++y) {
            for (int x = 0; x < res; ++x) {
                const size_t i = size_t(y) * res + x;
                const PixelHit h = out.hits[i];
                if (!h.found()) continue;
                origins[pending] = shadow_origin(cam, shadow, x, y, h);
                pixels[pending] = i;
                if (++pending == kRaysPerPacket) flush();
            }
            if (pending > 0) flush();  // packets stay within a row
        }
    });
    pt.shadow_ms = clock.ms();
    for (uint64_t n : rays) pt.shadow_rays += n;
    for (const TraceCounters& tc : work) pt.shadow_work += tc;
}

// occluded_lanes(origins, valid, n, dir, blocked, counters) fills blocked[i] for the valid lanes
// of a tile of n pixels in the tile's order, a lane valid where its pixel hit; a tile without hits
// makes no call.
template <class Engine>
void shadow_pass_tiles(const Engine& engine, const Camera& cam, const Shadow& shadow, Frame& out,
                       PassTimes& pt) {
    const int res = cam.res;
    const Tile tile = tile_of(engine);
    const int tile_rows = (res + tile.h - 1) / tile.h;
    tbb::enumerable_thread_specific<TraceCounters> work;
    tbb::enumerable_thread_specific<uint64_t> rays(0);
    Stopwatch clock;
    tbb::parallel_for(tbb::blocked_range<int>(0, tile_rows), [&](const tbb::blocked_range<int>& r) {
        TraceCounters& tc = work.local();
        uint64_t& n = rays.local();
        glm::vec3 origins[kMaxLanes];
        bool valid[kMaxLanes], blocked[kMaxLanes];
        for (int ty = r.begin(); ty < r.end(); ++ty)
            for (int x = 0; x < res; x += tile.w) {
                const int y0 = ty * tile.h;
                const int w = std::min(tile.w, res - x), h = std::min(tile.h, res - y0);
                const TileOrder o = tile_order(tile, w, h);
                int hits = 0;
                for (int k = 0; k < o.n; ++k) {
                    const int px = x + o.i[k], py = y0 + o.j[k];
                    const PixelHit& hit = out.hits[size_t(py) * res + px];
                    valid[k] = hit.found();
                    if (!hit.found()) continue;
                    origins[k] = shadow_origin(cam, shadow, px, py, hit);
                    ++hits;
                }
                if (hits == 0) continue;
                engine.occluded_lanes(origins, valid, o.n, shadow.sun, blocked, tc);
                for (int k = 0; k < o.n; ++k)
                    if (valid[k]) out.shadowed[size_t(y0 + o.j[k]) * res + x + o.i[k]] = blocked[k];
                n += uint64_t(hits);
            }
    });
    pt.shadow_ms = clock.ms();
    for (uint64_t n : rays) pt.shadow_rays += n;
    for (const TraceCounters& tc : work) pt.shadow_work += tc;
}

template <class Engine>
PassTimes trace_frame(const Engine& engine, const Camera& cam, const Shadow& shadow, Frame& out) {
    const int res = cam.res;
    out.hits.assign(size_t(res) * res, PixelHit{});
    out.shadowed.assign(size_t(res) * res, 0);
    PassTimes pt;
    primary_pass(engine, cam, out, pt);
    if constexpr (requires { engine.masked_shadows(); }) {
        if (engine.masked_shadows()) {
            shadow_pass_tiles(engine, cam, shadow, out, pt);
            return pt;
        }
    }
    shadow_pass_rows(engine, cam, shadow, out, pt);
    return pt;
}

// ---- the engines -------------------------------------------------------------------------------

// Packets of a tile's pixels (trace/trace.h), a 4x2 quad each, as the renderer traces a block's;
// without `packets`, a row's pixels one by one.
void closest_row(const MeshTraceTree& tree, bool packets, const glm::vec3& o, const glm::vec3* dirs,
                 int n, PixelHit* out, TraceCounters& tc) {
    Ray rays[kMaxLanes];
    Hit hits[kMaxLanes];
    glm::vec3 normals[kMaxLanes];
    for (int i = 0; i < n; ++i) {
        rays[i].origin = o;
        rays[i].dir = dirs[i];
    }
    if (packets)
        trace_closest_packet(tree, rays, n, hits, tc, normals);
    else
        for (int i = 0; i < n; ++i) hits[i] = trace_closest(tree, rays[i], tc, normals + i);
    for (int i = 0; i < n; ++i)
        out[i] = hits[i].found() ? PixelHit{hits[i].t, hits[i].prim, normals[i]} : PixelHit{};
}

// A row's shadow rays one by one (--no-packets), with one cache per thread along its rows of
// pixels, or none with --no-occluder-cache.
void occluded_row(const MeshTraceTree& tree, bool occluder_cache, const glm::vec3* origins,
                  const glm::vec3& d, int n, bool* blocked, TraceCounters& tc) {
    thread_local OccluderCache cache;
    for (int i = 0; i < n; ++i)
        blocked[i] = trace_any(tree, Ray{origins[i], d}, tc, occluder_cache ? &cache : nullptr);
}

// A tile's shadow rays, as the renderer traces a block's: the lit pixels' rays gathered in the
// tile's order into packets, with a cache started empty for the tile (the renderer's per light
// and block), or none with --no-occluder-cache.
void occluded_tile(const MeshTraceTree& tree, bool occluder_cache, const glm::vec3* origins,
                   const bool* valid, int n, const glm::vec3& d, bool* blocked, TraceCounters& tc) {
    OccluderCache cache;
    Ray rays[kMaxLanes];
    int lane[kMaxLanes], m = 0;
    for (int i = 0; i < n; ++i)
        if (valid[i]) {
            rays[m].origin = origins[i];
            rays[m].dir = d;
            lane[m++] = i;
        }
    bool any[kMaxLanes];
    trace_any_packet(tree, rays, m, any, tc, occluder_cache ? &cache : nullptr);
    for (int k = 0; k < m; ++k) blocked[lane[k]] = any[k];
}

// deformray's tiles: the renderer's 8x2 blocks of two 4x2 packets, or rows one ray at a time.
Tile deformray_tile(bool packets) {
    return packets ? Tile{8, 2, 4} : Tile{};
}

class DeformrayEngine {
  public:
    DeformrayEngine(const TriangleMesh& mesh, const BuildOptions& options, bool occluder_cache,
                    bool packets)
        : mesh_(mesh), options_(options), occluder_cache_(occluder_cache), packets_(packets) {}
    void reset() {
        bvh_ = Bvh{};
        trace_ = MeshTraceTree{};
    }
    // Includes deriving the trace tree from the binary one, also timed apart.
    void build() {
        lend_packet_memory(trace_, workspace_);  // as rebuild_mesh_tree, with the parts timed
        rebuild_bvh(bvh_, mesh_, options_, workspace_);
        Stopwatch clock;
        remake_trace_tree(trace_, bvh_, mesh_);
        trace_tree_ms.push_back(clock.ms());
    }
    // The binary tree and the trace tree together, as the renderer refits them.
    void refit() { refit_mesh_tree(bvh_, trace_, mesh_); }
    const Bvh& tree() const { return bvh_; }
    const MeshTraceTree& trace() const { return trace_; }
    const BuildWorkspace& workspace() const { return workspace_; }

    std::vector<double> trace_tree_ms;  // every build's, all runs

    Tile tile() const { return deformray_tile(packets_); }
    bool masked_shadows() const { return packets_; }
    void closest(const glm::vec3& o, const glm::vec3* dirs, int n, PixelHit* out,
                 TraceCounters& tc) const {
        closest_row(trace_, packets_, o, dirs, n, out, tc);
    }
    void occluded_lanes(const glm::vec3* origins, const bool* valid, int n, const glm::vec3& d,
                        bool* blocked, TraceCounters& tc) const {
        occluded_tile(trace_, occluder_cache_, origins, valid, n, d, blocked, tc);
    }
    void occluded(const glm::vec3* origins, const glm::vec3& d, int n, bool* blocked,
                  TraceCounters& tc) const {
        occluded_row(trace_, occluder_cache_, origins, d, n, blocked, tc);
    }

  private:
    const TriangleMesh& mesh_;
    BuildOptions options_;
    bool occluder_cache_;
    bool packets_;
    Bvh bvh_;
    BuildWorkspace workspace_;  // kept across rebuilds, as the renderer's scene keeps its own
    MeshTraceTree trace_;
};

// deformray's tree kept by a MaintainedTree, as the renderer keeps a moving mesh's, under any
// rebuild policy. A temporal policy sees the frames ahead (the workload's pose is a pure function
// of the frame): their poses are computed on a copy of the mesh, and that posing is left out of
// the update's time, as every sequence leaves out posing the frame itself.
class PolicyEngine {
  public:
    PolicyEngine(const Workload& w, int frames, const BuildOptions& options, bool occluder_cache,
                 bool packets)
        : workload_(w),
          ahead_mesh_(w.mesh),
          frames_(frames),
          options_(options),
          occluder_cache_(occluder_cache),
          packets_(packets) {
        future_.first_frame = 0;
        future_.last_frame = frames - 1;
        future_.render_end = frames - 1;
        future_.boxes = [this](std::span<const int64_t> f) { return boxes_ahead(f); };
    }
    void reset() { tree_ = MaintainedTree{}; }
    // The tree brought to `frame` (the mesh posed there) under `policy`: the maintenance's time,
    // without posing the frames ahead.
    TreeStep update(int64_t frame, const RebuildPolicy& policy) {
        posing_ms_ = 0;
        TreeStep step = tree_.update(frame, policy, false, workload_.mesh, options_, workspace_,
                                     policy.looks_ahead() ? &future_ : nullptr);
        step.ms = std::max(0.0, step.ms - posing_ms_);
        return step;
    }
    void on_render(double render_ms, double work_per_ray) {
        tree_.on_render(render_ms, work_per_ray, work_per_ray);
    }
    // A full build at `frame`, whatever the policy (the mesh posed there).
    void rebuild(int64_t frame) { tree_.rebuild(frame, workload_.mesh, options_, workspace_); }

    Tile tile() const { return deformray_tile(packets_); }
    bool masked_shadows() const { return packets_; }
    void closest(const glm::vec3& o, const glm::vec3* dirs, int n, PixelHit* out,
                 TraceCounters& tc) const {
        closest_row(tree_.trace(), packets_, o, dirs, n, out, tc);
    }
    void occluded_lanes(const glm::vec3* origins, const bool* valid, int n, const glm::vec3& d,
                        bool* blocked, TraceCounters& tc) const {
        occluded_tile(tree_.trace(), occluder_cache_, origins, valid, n, d, blocked, tc);
    }
    void occluded(const glm::vec3* origins, const glm::vec3& d, int n, bool* blocked,
                  TraceCounters& tc) const {
        occluded_row(tree_.trace(), occluder_cache_, origins, d, n, blocked, tc);
    }

  private:
    std::span<const std::span<const Aabb>> boxes_ahead(std::span<const int64_t> frames) {
        ahead_boxes_.resize(std::max(ahead_boxes_.size(), frames.size()));
        ahead_spans_.clear();
        for (size_t i = 0; i < frames.size(); ++i) {
            Stopwatch clock;
            workload_.deform(ahead_mesh_, int(frames[i]), frames_);
            posing_ms_ += clock.ms();
            fill_triangle_boxes(ahead_mesh_, ahead_boxes_[i]);
            ahead_spans_.emplace_back(ahead_boxes_[i]);
        }
        return ahead_spans_;
    }

    const Workload& workload_;
    TriangleMesh ahead_mesh_;  // posed at the frames ahead
    int frames_;
    BuildOptions options_;
    bool occluder_cache_;
    bool packets_;
    MaintainedTree tree_;
    BuildWorkspace workspace_;
    FutureBoxes future_;
    std::vector<std::vector<Aabb>> ahead_boxes_;
    std::vector<std::span<const Aabb>> ahead_spans_;
    double posing_ms_ = 0;
};

// Embree device errors arrive through a callback; they are kept and thrown after the call.
struct EmbreeErrors {
    std::string first;
};

void on_embree_error(void* user, RTCError code, const char* message) {
    auto* errors = static_cast<EmbreeErrors*>(user);
    if (errors->first.empty())
        errors->first =
            "Embree error " + std::to_string(int(code)) + ": " + (message ? message : "");
}

class EmbreeDevice {
  public:
    // isa: Embree's instruction set ("avx2", ...); empty: the best this CPU runs.
    EmbreeDevice(int threads, const std::string& isa) {
        std::string config = threads > 0 ? "threads=" + std::to_string(threads) : "";
        if (!isa.empty()) config += (config.empty() ? "isa=" : ",isa=") + isa;
        device_ = rtcNewDevice(config.c_str());
        if (!device_)
            throw std::runtime_error("rtcNewDevice(\"" + config + "\") failed: Embree error " +
                                     std::to_string(int(rtcGetDeviceError(nullptr))));
        rtcSetDeviceErrorFunction(device_, on_embree_error, &errors_);
    }
    ~EmbreeDevice() { rtcReleaseDevice(device_); }
    EmbreeDevice(const EmbreeDevice&) = delete;
    EmbreeDevice& operator=(const EmbreeDevice&) = delete;
    RTCDevice get() const { return device_; }
    void check(const char* what) {
        if (!errors_.first.empty()) {
            const std::string e = errors_.first;
            errors_.first.clear();
            throw std::runtime_error(std::string(what) + ": " + e);
        }
    }

  private:
    RTCDevice device_ = nullptr;
    EmbreeErrors errors_;
};

// How one Embree column traces and builds, spelled in --embree-modes as words joined by '+': a ray
// API (single: rtcIntersect1/rtcOccluded1 per ray; packet8: rtcIntersect8/rtcOccluded8 over a
// row's 8 pixels; packet16: rtcIntersect16/rtcOccluded16 over 4x4 tiles), then any of high (the
// rebuilt trees at RTC_BUILD_QUALITY_HIGH instead of MEDIUM), robust (RTC_SCENE_FLAG_ROBUST, the
// rebuilt and the refit trees) and coherent (packets traced with
// RTC_INTERSECT_CONTEXT_FLAG_COHERENT, Embree's hint for rays that travel together).
enum class EmbreeApi { single, packet8, packet16 };

struct EmbreeMode {
    std::string name;
    EmbreeApi api = EmbreeApi::single;
    bool high = false;
    bool robust = false;
    bool coherent = false;
    // A refit tree is the same at any build quality: a HIGH mode runs no refit sequence.
    bool refits() const { return !high; }
    bool packets() const { return api != EmbreeApi::single; }
    bool same_tree(const EmbreeMode& o) const { return high == o.high && robust == o.robust; }
    bool same_as(const EmbreeMode& o) const {
        return api == o.api && same_tree(o) && coherent == o.coherent;
    }
};

EmbreeMode parse_embree_mode(const std::string& spelling) {
    const std::string bad = "--embree-modes: '" + spelling + "': ";
    EmbreeMode m{spelling};
    int apis = 0;
    std::stringstream in(spelling);
    for (std::string word; std::getline(in, word, '+');) {
        if (word == "single" || word == "packet8" || word == "packet16") {
            ++apis;
            m.api = word == "single"    ? EmbreeApi::single
                    : word == "packet8" ? EmbreeApi::packet8
                                        : EmbreeApi::packet16;
        } else if (word == "high") {
            m.high = true;
        } else if (word == "robust") {
            m.robust = true;
        } else if (word == "coherent") {
            m.coherent = true;
        } else {
            throw InputError(bad +
                             "expected single, packet8 or packet16 and any of high, robust, "
                             "coherent, joined by +");
        }
    }
    if (spelling.empty() || spelling.back() == '+') throw InputError(bad + "an empty word");
    if (apis > 1) throw InputError(bad + "more than one of single, packet8, packet16");
    if (m.coherent && !m.packets()) throw InputError(bad + "coherent needs packet8 or packet16");
    return m;
}

// The modes in the order given, repeats dropped; plain single first, run whether named or not:
// it is the yardstick of the single-ray table and of the packet engines' check.
std::vector<EmbreeMode> parse_embree_modes(const std::string& list) {
    std::vector<EmbreeMode> modes{EmbreeMode{"single"}};
    std::stringstream in(list);
    for (std::string item; std::getline(in, item, ',');) {
        const EmbreeMode m = parse_embree_mode(item);
        if (std::none_of(modes.begin(), modes.end(),
                         [&](const EmbreeMode& k) { return k.same_as(m); }))
            modes.push_back(m);
    }
    return modes;
}

// Embree's N-ray packet types and calls, N = 8 or 16.
template <int N>
struct EmbreePacket;
template <>
struct EmbreePacket<8> {
    using RayHit = RTCRayHit8;
    using Ray = RTCRay8;
    static void intersect(const int* valid, RTCScene s, RTCIntersectContext* c, RayHit* r) {
        rtcIntersect8(valid, s, c, r);
    }
    static void occluded(const int* valid, RTCScene s, RTCIntersectContext* c, Ray* r) {
        rtcOccluded8(valid, s, c, r);
    }
};
template <>
struct EmbreePacket<16> {
    using RayHit = RTCRayHit16;
    using Ray = RTCRay16;
    static void intersect(const int* valid, RTCScene s, RTCIntersectContext* c, RayHit* r) {
        rtcIntersect16(valid, s, c, r);
    }
    static void occluded(const int* valid, RTCScene s, RTCIntersectContext* c, Ray* r) {
        rtcOccluded16(valid, s, c, r);
    }
};

// Lane i of a packet, with the single-ray calls' conventions: tnear 0, tfar infinity.
template <class RayN>
void set_lane(RayN& r, int i, const glm::vec3& o, const glm::vec3& d) {
    r.org_x[i] = o.x;
    r.org_y[i] = o.y;
    r.org_z[i] = o.z;
    r.tnear[i] = 0.f;
    r.dir_x[i] = d.x;
    r.dir_y[i] = d.y;
    r.dir_z[i] = d.z;
    r.time[i] = 0.f;
    r.tfar[i] = kInf;
    r.mask[i] = ~0u;
    r.id[i] = unsigned(i);
    r.flags[i] = 0;
}

RTCIntersectContext packet_context(bool coherent) {
    RTCIntersectContext context;
    rtcInitIntersectContext(&context);
    if (coherent) context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    return context;
}

// Lanes [n, N) are invalid; they still hold a finite ray (lane 0's) so that no lane is read
// uninitialised.
template <int N>
void closest_packet(RTCScene scene, bool coherent, const glm::vec3& o, const glm::vec3* dirs, int n,
                    PixelHit* out) {
    using P = EmbreePacket<N>;
    alignas(64) int valid[N];
    typename P::RayHit rh;
    for (int i = 0; i < N; ++i) {
        valid[i] = i < n ? -1 : 0;
        set_lane(rh.ray, i, o, dirs[i < n ? i : 0]);
        rh.hit.geomID[i] = rh.hit.primID[i] = rh.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
    }
    RTCIntersectContext context = packet_context(coherent);
    P::intersect(valid, scene, &context, &rh);
    for (int i = 0; i < n; ++i)
        out[i] = rh.hit.geomID[i] == RTC_INVALID_GEOMETRY_ID
                     ? PixelHit{}
                     : PixelHit{rh.ray.tfar[i],
                                rh.hit.primID[i],
                                {rh.hit.Ng_x[i], rh.hit.Ng_y[i], rh.hit.Ng_z[i]}};
}

// Lanes valid where use[i], at least one of them (a tile without hits makes no call); an invalid
// lane holds the first valid lane's ray, as origins[] holds nothing for it.
template <int N>
void occluded_packet(RTCScene scene, bool coherent, const glm::vec3* origins, const bool* use,
                     int n, const glm::vec3& d, bool* blocked) {
    using P = EmbreePacket<N>;
    const int first = int(std::find(use, use + n, true) - use);
    alignas(64) int valid[N];
    typename P::Ray ray;
    for (int i = 0; i < N; ++i) {
        const bool on = i < n && use[i];
        valid[i] = on ? -1 : 0;
        set_lane(ray, i, origins[on ? i : first], d);
    }
    RTCIntersectContext context = packet_context(coherent);
    P::occluded(valid, scene, &context, &ray);
    for (int i = 0; i < n; ++i) blocked[i] = use[i] && ray.tfar[i] == -kInf;
}

// One triangle geometry in one scene. The vertex buffer is shared with mesh.current (padded, see
// workload.h): the deformer writes it, then rtcUpdateGeometryBuffer + rtcCommitGeometry +
// rtcCommitScene rebuild or refit.
// - Rebuild mode: scene and geometry at RTC_BUILD_QUALITY_MEDIUM, or HIGH for a high mode: every
//   commit is a full build (Embree 3.13 picks BVH8BuilderSAH, BVH8 with Triangle4 leaves on AVX;
//   HIGH adds spatial splits).
// - Refit mode: the geometry at RTC_BUILD_QUALITY_REFIT. Embree honours a per-geometry quality
//   only in the two-level structure of a scene at RTC_BUILD_QUALITY_LOW
//   (rtcSetGeometryBuildQuality(3)), so the scene gets LOW; and it needs RTC_SCENE_FLAG_DYNAMIC
//   too: without it Embree makes the accel immutable after each commit and recreates it (a full
//   build, at build cost) on the next one, so REFIT never refits (measured with 3.13.5).
// A robust mode adds RTC_SCENE_FLAG_ROBUST to either.
class EmbreeEngine {
  public:
    EmbreeEngine(EmbreeDevice& device, const TriangleMesh& mesh, bool refit_mode,
                 const EmbreeMode& mode)
        : device_(device), mesh_(mesh), refit_mode_(refit_mode), mode_(mode) {
        indices_.resize(3 * mesh.triangle_count() + 4);  // + 16 bytes Embree may read past the end
        std::memcpy(indices_.data(), mesh.indices.data(),
                    mesh.triangle_count() * sizeof(glm::uvec3));
    }
    ~EmbreeEngine() { release(); }
    EmbreeEngine(const EmbreeEngine&) = delete;
    EmbreeEngine& operator=(const EmbreeEngine&) = delete;

    // A new scene and geometry, not yet built (untimed).
    void reset() {
        release();
        RTCDevice dev = device_.get();
        scene_ = rtcNewScene(dev);
        rtcSetSceneFlags(scene_, RTCSceneFlags((refit_mode_ ? RTC_SCENE_FLAG_DYNAMIC : 0) |
                                               (mode_.robust ? RTC_SCENE_FLAG_ROBUST : 0)));
        const RTCBuildQuality built =
            mode_.high ? RTC_BUILD_QUALITY_HIGH : RTC_BUILD_QUALITY_MEDIUM;
        rtcSetSceneBuildQuality(scene_, refit_mode_ ? RTC_BUILD_QUALITY_LOW : built);
        geom_ = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_TRIANGLE);
        rtcSetGeometryBuildQuality(geom_, refit_mode_ ? RTC_BUILD_QUALITY_REFIT : built);
        rtcSetSharedGeometryBuffer(geom_, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                   mesh_.current.data(), 0, sizeof(glm::vec3),
                                   mesh_.vertex_count());
        rtcSetSharedGeometryBuffer(geom_, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                   indices_.data(), 0, 3 * sizeof(uint32_t),
                                   mesh_.triangle_count());
        rtcCommitGeometry(geom_);
        rtcAttachGeometry(scene_, geom_);
        committed_ = false;
        device_.check("creating the Embree scene");
    }
    // The first commit builds; later ones rebuild (rebuild mode) or refit (refit mode).
    void build() { update(); }
    void refit() { update(); }
    // Frees the tree between sequences, so that at most one Embree tree is alive at a time.
    void release() {
        if (geom_) rtcReleaseGeometry(geom_);
        if (scene_) rtcReleaseScene(scene_);
        geom_ = nullptr;
        scene_ = nullptr;
    }

    Tile tile() const { return mode_.api == EmbreeApi::packet16 ? Tile{4, 4, 4} : Tile{8, 1, 8}; }
    bool masked_shadows() const { return mode_.packets(); }

    void closest(const glm::vec3& o, const glm::vec3* dirs, int n, PixelHit* out,
                 TraceCounters& tc) const {
        if (mode_.api == EmbreeApi::packet8)
            closest_packet<8>(scene_, mode_.coherent, o, dirs, n, out);
        else if (mode_.api == EmbreeApi::packet16)
            closest_packet<16>(scene_, mode_.coherent, o, dirs, n, out);
        else
            for (int i = 0; i < n; ++i) out[i] = closest(o, dirs[i], tc);
    }
    // Single rays: one rtcOccluded1 per hit.
    void occluded(const glm::vec3* origins, const glm::vec3& d, int n, bool* blocked,
                  TraceCounters& tc) const {
        for (int i = 0; i < n; ++i) blocked[i] = occluded(origins[i], d, tc);
    }
    // Packets: one call per tile, masked to the lanes that hit.
    void occluded_lanes(const glm::vec3* origins, const bool* valid, int n, const glm::vec3& d,
                        bool* blocked, TraceCounters&) const {
        if (mode_.api == EmbreeApi::packet16)
            occluded_packet<16>(scene_, mode_.coherent, origins, valid, n, d, blocked);
        else
            occluded_packet<8>(scene_, mode_.coherent, origins, valid, n, d, blocked);
    }
    PixelHit closest(const glm::vec3& o, const glm::vec3& d, TraceCounters&) const {
        RTCIntersectContext context;
        rtcInitIntersectContext(&context);
        RTCRayHit rh;
        rh.ray.org_x = o.x;
        rh.ray.org_y = o.y;
        rh.ray.org_z = o.z;
        rh.ray.tnear = 0.f;
        rh.ray.dir_x = d.x;
        rh.ray.dir_y = d.y;
        rh.ray.dir_z = d.z;
        rh.ray.time = 0.f;
        rh.ray.tfar = kInf;
        rh.ray.mask = ~0u;
        rh.ray.id = 0;
        rh.ray.flags = 0;
        rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
        rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
        rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
        rtcIntersect1(scene_, &context, &rh);
        if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return {};
        return {rh.ray.tfar, rh.hit.primID, {rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z}};
    }
    bool occluded(const glm::vec3& o, const glm::vec3& d, TraceCounters&) const {
        RTCIntersectContext context;
        rtcInitIntersectContext(&context);
        RTCRay ray;
        ray.org_x = o.x;
        ray.org_y = o.y;
        ray.org_z = o.z;
        ray.tnear = 0.f;
        ray.dir_x = d.x;
        ray.dir_y = d.y;
        ray.dir_z = d.z;
        ray.time = 0.f;
        ray.tfar = kInf;
        ray.mask = ~0u;
        ray.id = 0;
        ray.flags = 0;
        rtcOccluded1(scene_, &context, &ray);
        return ray.tfar == -kInf;
    }

  private:
    void update() {
        if (committed_) {
            rtcUpdateGeometryBuffer(geom_, RTC_BUFFER_TYPE_VERTEX, 0);
            rtcCommitGeometry(geom_);
        }
        rtcCommitScene(scene_);
        committed_ = true;
        device_.check("committing the Embree scene");
    }
    EmbreeDevice& device_;
    const TriangleMesh& mesh_;
    bool refit_mode_;
    EmbreeMode mode_;
    std::vector<uint32_t> indices_;
    RTCScene scene_ = nullptr;
    RTCGeometry geom_ = nullptr;
    bool committed_ = false;
};

// ---- sequences ---------------------------------------------------------------------------------

// every = 0: build at frame 0, refit ever after; 1: build every frame; N: build when f % N == 0.
std::string policy_name(int every) {
    return every == 0 ? "refit" : every == 1 ? "rebuild" : "every:" + std::to_string(every);
}

// All runs of one engine under one policy.
struct PolicyResult {
    std::string policy;
    std::vector<double> build_ms, refit_ms;  // every build and every refit of every run
    std::vector<double> frame_ms;            // per run: the sequence's mean frame time
    std::vector<double> last_primary_ms, last_shadow_ms;  // the last frame's passes, every run
    uint64_t last_shadow_rays = 0;
    TraceCounters last_work, last_shadow_work;  // the last frame's rays (deformray)
    std::optional<TreeMetrics> last_tree;       // deformray's tree at the last frame
    std::vector<Frame> recorded;                // the last run's frames at sample_frames
};

struct Setup {
    Workload& workload;
    Camera camera;
    Shadow shadow;
    int frames;
    // Evenly spaced frames from 0 to F-1: the frames compared between engines, and the frames a
    // rebuild-every-frame sequence is timed on (its frames carry no state from one to the next).
    std::vector<int> sample_frames;
    bool sample_rebuild = true;
    int trace_repeats = 3;
};

// One run: the whole sequence, frame 0 to F-1 (rebuild every frame: the sample frames when
// sample_rebuild). Posing the mesh is untimed (the same for both engines); a frame's time is its
// tree update plus its primary and shadow passes.
template <class Engine>
void run_sequence(Engine& engine, int every, const Setup& s, bool record, PolicyResult& out) {
    std::vector<int> frames;
    if (every == 1 && s.sample_rebuild)
        frames = s.sample_frames;
    else
        for (int f = 0; f < s.frames; ++f) frames.push_back(f);
    Frame frame;
    double total_ms = 0;
    if (record) out.recorded.clear();
    for (int f : frames) {
        s.workload.pose(f, s.frames);
        if (f == frames.front()) engine.reset();
        const bool rebuild = f == frames.front() || every == 1 || (every > 1 && f % every == 0);
        Stopwatch clock;
        if (rebuild)
            engine.build();
        else
            engine.refit();
        const double update_ms = clock.ms();
        (rebuild ? out.build_ms : out.refit_ms).push_back(update_ms);
        const PassTimes pt = trace_frame(engine, s.camera, s.shadow, frame);
        total_ms += update_ms + pt.primary_ms + pt.shadow_ms;
        if (f == s.frames - 1) {
            // Throughput: the last frame's passes, traced trace_repeats times in all (one pass
            // takes tens of ms, short enough for a busy machine to spoil one sample).
            out.last_primary_ms.push_back(pt.primary_ms);
            out.last_shadow_ms.push_back(pt.shadow_ms);
            out.last_shadow_rays = pt.shadow_rays;
            out.last_work = pt.primary_work;
            out.last_shadow_work = pt.shadow_work;
            Frame again;
            for (int k = 1; k < s.trace_repeats; ++k) {
                const PassTimes more = trace_frame(engine, s.camera, s.shadow, again);
                out.last_primary_ms.push_back(more.primary_ms);
                out.last_shadow_ms.push_back(more.shadow_ms);
            }
        }
        if (record &&
            std::find(s.sample_frames.begin(), s.sample_frames.end(), f) != s.sample_frames.end())
            out.recorded.push_back(frame);
    }
    out.frame_ms.push_back(total_ms / double(frames.size()));
}

// All runs of deformray's tree under one rebuild policy of the renderer's.
struct MaintainedResult {
    RebuildPolicy policy;
    std::vector<double> frame_ms;  // per run: the sequence's mean frame time
    uint32_t builds = 0;           // full builds in the last run
};

// Box and triangle tests per ray of a frame's primary and shadow rays.
double work_per_ray(const Frame& frame, const PassTimes& pt) {
    const double rays = double(frame.hits.size()) + double(pt.shadow_rays);
    const TraceCounters& p = pt.primary_work;
    const TraceCounters& sh = pt.shadow_work;
    const double work = double(p.box_tests + p.tri_tests + sh.box_tests + sh.tri_tests);
    return rays > 0 ? work / rays : 0;
}

// One run, frame 0 to F-1, timed as run_sequence times a frame. After each frame the tree learns
// its render time and its work per ray (primary and shadow rays; the mesh's tree does all of a
// frame's work), which only auto weighs.
void run_policy_sequence(PolicyEngine& engine, const Setup& s, MaintainedResult& out) {
    Frame frame;
    double total_ms = 0;
    out.builds = 0;
    engine.reset();
    for (int f = 0; f < s.frames; ++f) {
        s.workload.pose(f, s.frames);
        const TreeStep step = engine.update(f, out.policy);
        out.builds += step.built;
        const PassTimes pt = trace_frame(engine, s.camera, s.shadow, frame);
        engine.on_render(pt.primary_ms + pt.shadow_ms, work_per_ray(frame, pt));
        total_ms += step.ms + pt.primary_ms + pt.shadow_ms;
    }
    out.frame_ms.push_back(total_ms / double(s.frames));
}

// Embree under one mode: its engines and their results. A mode that does not refit (high) has
// no refit engine, and its refit figures are left out.
struct EmbreeRun {
    EmbreeMode mode;
    std::unique_ptr<EmbreeEngine> refit, rebuild;
    PolicyResult refitted, rebuilt;
};

std::vector<EmbreeRun> make_embree_runs(const std::vector<EmbreeMode>& modes, EmbreeDevice& device,
                                        const TriangleMesh& mesh) {
    std::vector<EmbreeRun> runs;
    for (const EmbreeMode& m : modes) {
        EmbreeRun& r = runs.emplace_back(EmbreeRun{m, nullptr, nullptr, {}, {}});
        if (m.refits()) r.refit = std::make_unique<EmbreeEngine>(device, mesh, true, m);
        r.rebuild = std::make_unique<EmbreeEngine>(device, mesh, false, m);
        r.refitted.policy = "refit";
        r.rebuilt.policy = "rebuild";
    }
    return runs;
}

// One run of every mode, each tree freed after its sequence.
void run_embree_modes(std::vector<EmbreeRun>& runs, const Setup& s, bool record) {
    for (EmbreeRun& r : runs) {
        if (r.refit) {
            run_sequence(*r.refit, 0, s, record, r.refitted);
            r.refit->release();
        }
        run_sequence(*r.rebuild, 1, s, record, r.rebuilt);
        r.rebuild->release();
    }
}

// ---- memory, each engine in a process of its own (memory.h) ------------------------------------

// The engines a memory child measures, deformray first (the tables' ratio is against it).
const std::vector<std::string>& memory_engines() {
    static const std::vector<std::string> engines{"deformray", "deformray-maintained",
                                                  "embree-medium", "embree-refit", "embree-high"};
    return engines;
}

// A named workload, or torus-N: the procedural torus of about N triangles (--memory-mesh).
Workload make_memory_workload(const std::string& name, const EmbreeArgs& a) {
    const std::string torus = "torus-";
    if (name.compare(0, torus.size(), torus) == 0)
        return make_torus_workload(parse_count(name.substr(torus.size()), "--workload"));
    return make_workload(name, a.mesh, a.subdiv);
}

struct MemoryRun {
    Workload& workload;
    Camera camera;
    Shadow shadow;
    int frames;
    Frame frame;  // allocated before the baseline: the image is the benchmark's, not the engine's
};

// One engine's work in a memory child.
struct MemorySteps {
    std::function<void()> build, rebuild;
    std::function<void()> refit;  // empty: the comparison rebuilds this engine every frame
    std::function<void(const PassTimes&)> rendered = [](const PassTimes&) {};
    // The engine's structures by component, read after the first build and after the rebuild.
    std::function<void(std::vector<MemoryComponent>&)> components =
        [](std::vector<MemoryComponent>&) {};
};

// The work as the comparison does it: the first build, one frame's primary and shadow rays, a
// refit after the next frame's pose, and a rebuild after the pose of the frame after; the
// resident set and its peak after each.
template <class Engine>
void memory_steps(const Engine& tracer, const MemorySteps& steps, MemoryRun& m, MemoryReport& r) {
    const MemoryBaseline base;
    auto phase = [&](const char* name) {
        const uint64_t held = base.held_above();  // first: the peak is at least the resident set
        r.phases.push_back({name, base.peak_above(), held});
    };
    steps.build();
    phase("build");
    steps.components(r.components);
    steps.rendered(trace_frame(tracer, m.camera, m.shadow, m.frame));
    phase("rays");
    if (steps.refit) {
        m.workload.pose(1 % m.frames, m.frames);
        steps.refit();
        phase("refit");
    }
    m.workload.pose(2 % m.frames, m.frames);
    steps.rebuild();
    phase("rebuild");
    steps.components(r.components_rebuilt);
    r.baseline = base.bytes();
    r.peak_reset = base.peak_reset();
}

// deformray through the comparison's DeformrayEngine: rebuild_bvh and remake_trace_tree into
// storage kept across builds, refit_mesh_tree.
void measure_deformray(const EmbreeArgs& a, MemoryRun& m, MemoryReport& r) {
    DeformrayEngine engine(m.workload.mesh, a.options, a.occluder_cache, a.packets);
    MemorySteps steps;
    steps.build = [&] { engine.build(); };
    steps.refit = [&] { engine.refit(); };
    steps.rebuild = [&] { engine.build(); };
    steps.components = [&](std::vector<MemoryComponent>& out) {
        out = deformray_components(m.workload.mesh, engine.tree(), engine.trace(),
                                   engine.workspace());
    };
    r.label = "deformray";
    memory_steps(engine, steps, m, r);
}

// deformray's tree kept by a MaintainedTree under --memory-policy, as the renderer keeps it: the
// policy's updates at the first two frames, then a full build. The engine's copy of the mesh
// for the frames ahead comes before the baseline.
void measure_maintained(const EmbreeArgs& a, MemoryRun& m, MemoryReport& r) {
    const RebuildPolicy policy = parse_policy_list(a.memory_policy).at(0);
    PolicyEngine engine(m.workload, m.frames, a.options, a.occluder_cache, a.packets);
    MemorySteps steps;
    steps.build = [&] { engine.update(0, policy); };
    steps.refit = [&] { engine.update(1 % m.frames, policy); };
    steps.rebuild = [&] { engine.rebuild(2 % m.frames); };
    steps.rendered = [&](const PassTimes& pt) {
        engine.on_render(pt.primary_ms + pt.shadow_ms, work_per_ray(m.frame, pt));
    };
    r.label = "deformray MaintainedTree " + policy.spelling();
    memory_steps(engine, steps, m, r);
}

// Embree's scene as the comparison makes it. The device and the engine's padded copy of the
// indices (which Embree could share with a padded mesh) come before the baseline. A rebuild
// scene's commits are all builds; a refit scene never rebuilds in place: its rebuild is a new
// scene, as each of its sequences starts with.
void measure_embree(const EmbreeArgs& a, const std::string& isa, MemoryRun& m, MemoryReport& r) {
    EmbreeDevice device(a.threads, isa);
    const bool high = r.engine == "embree-high";
    EmbreeMode mode{high ? "high" : "single"};
    mode.high = high;
    const bool refit_scene = r.engine == "embree-refit";
    EmbreeEngine engine(device, m.workload.mesh, refit_scene, mode);
    MemorySteps steps;
    steps.build = [&] {
        engine.reset();
        engine.build();
    };
    if (refit_scene) steps.refit = [&] { engine.refit(); };
    steps.rebuild = refit_scene ? steps.build : [&] { engine.build(); };
    r.label = refit_scene ? "Embree refit scene (DYNAMIC)"
                          : std::string("Embree ") + (high ? "HIGH" : "MEDIUM") + " rebuild scene";
    memory_steps(engine, steps, m, r);
}

// The child: one engine on --workload, its report on stdout.
int run_memory_child(const EmbreeArgs& a, const std::string& embree_isa) {
    Workload w = make_memory_workload(a.workload, a);
    MemoryRun m{w, Camera(w, a.resolution), Shadow{}, a.frames, {}};
    m.shadow.offset = 1e-4f * w.diag;
    w.pose(0, a.frames);
    m.frame.hits.assign(size_t(a.resolution) * a.resolution, PixelHit{});
    m.frame.shadowed.assign(m.frame.hits.size(), 0);
    MemoryReport r;
    r.engine = a.memory_child;
    r.triangles = w.mesh.triangle_count();
    if (r.engine == "deformray")
        measure_deformray(a, m, r);
    else if (r.engine == "deformray-maintained")
        measure_maintained(a, m, r);
    else
        measure_embree(a, embree_isa, m, r);
    write_report(stdout, r);
    return 0;
}

// The child's command line: this run's options that shape the workload and the engines.
std::vector<std::string> memory_child_args(const EmbreeArgs& a, const std::string& engine,
                                           const std::string& workload) {
    std::vector<std::string> args{"--simd",
                                  to_string(trace_isa()),
                                  "embree",
                                  "--memory-child",
                                  engine,
                                  "--workload",
                                  workload,
                                  "--mesh",
                                  a.mesh,
                                  "--subdiv",
                                  std::to_string(a.subdiv),
                                  "--threads",
                                  std::to_string(a.threads),
                                  "--frames",
                                  std::to_string(a.frames),
                                  "--res",
                                  std::to_string(a.resolution),
                                  "--leaf-size",
                                  std::to_string(a.options.leaf_size),
                                  "--bins",
                                  std::to_string(a.options.sah_bins),
                                  "--isa",
                                  a.isa,
                                  "--memory-policy",
                                  a.memory_policy};
    if (!a.occluder_cache) args.push_back("--no-occluder-cache");
    if (!a.packets) args.push_back("--no-packets");
    return args;
}

struct MemoryChildError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// Every engine's child on one workload, one after the other.
struct MemoryTable {
    std::string workload;
    std::vector<MemoryReport> reports;  // in memory_engines() order
    double seconds = 0;

    // Peak bytes per triangle of one engine.
    double peak(const std::string& engine) const {
        for (const MemoryReport& r : reports)
            if (r.engine == engine) return r.per_triangle(r.peak());
        return 0;
    }
};

MemoryTable measure_memory(const EmbreeArgs& a, const std::string& workload) {
    MemoryTable t{workload, {}, 0};
    Stopwatch clock;
    for (const std::string& e : memory_engines()) {
        try {
            t.reports.push_back(parse_report(run_self(memory_child_args(a, e, workload)), e));
        } catch (const std::runtime_error& err) {
            throw MemoryChildError("the memory child of " + e + " on " + workload +
                                   " failed: " + err.what());
        }
    }
    t.seconds = clock.ms() / 1e3;
    return t;
}

void print_memory(const MemoryTable& t) {
    print_memory_table(t.workload, t.reports);
    std::printf("    (%zu child processes in %.1f s)\n", t.reports.size(), t.seconds);
    print_components(t.reports.front());
    std::fflush(stdout);
}

// ---- correctness -------------------------------------------------------------------------------

struct Agreement {
    uint64_t pixels = 0, agree = 0, identical = 0;
    uint64_t same_prim = 0;  // hit/miss agree and the hits found the same triangle
    uint64_t shadow_compared = 0, shadow_agree = 0;
    double percent() const { return pixels ? 100.0 * double(agree) / double(pixels) : 0; }
    double same_prim_percent() const {
        return pixels ? 100.0 * double(same_prim) / double(pixels) : 0;
    }
    double identical_percent() const {
        return pixels ? 100.0 * double(identical) / double(pixels) : 0;
    }
    double shadow_percent() const {
        return shadow_compared ? 100.0 * double(shadow_agree) / double(shadow_compared) : 100;
    }
};

// Hit/miss agree, and hits' t within 1e-4 relative; shadows compared where both agree on a hit.
Agreement compare(const std::vector<Frame>& a, const std::vector<Frame>& b) {
    Agreement g;
    for (size_t k = 0; k < std::min(a.size(), b.size()); ++k)
        for (size_t i = 0; i < a[k].hits.size(); ++i) {
            const PixelHit ha = a[k].hits[i], hb = b[k].hits[i];
            ++g.pixels;
            bool ok = ha.found() == hb.found();
            if (ok && ha.found())
                ok = std::abs(ha.t - hb.t) <= 1e-4f * std::max(std::abs(ha.t), std::abs(hb.t));
            g.agree += ok;
            g.same_prim += ha.found() == hb.found() && ha.prim == hb.prim;
            g.identical += ha.found() == hb.found() && ha.prim == hb.prim &&
                           (!ha.found() || ha.t == hb.t) && a[k].shadowed[i] == b[k].shadowed[i];
            if (ok && ha.found()) {
                ++g.shadow_compared;
                g.shadow_agree += a[k].shadowed[i] == b[k].shadowed[i];
            }
        }
    return g;
}

// ---- the table ---------------------------------------------------------------------------------

std::string fmt(const std::optional<double>& v, const char* spec = "%.2f") {
    if (!v) return "-";
    char buf[32];
    std::snprintf(buf, sizeof buf, spec, *v);
    return buf;
}

struct Target {
    std::string name;
    double ratio;
    double bound;
    bool at_most;  // ratio <= bound, else ratio >= bound
    bool met() const { return at_most ? ratio <= bound : ratio >= bound; }
};

// bound: "<= b" or ">= b".
Target make_target(const std::string& name, double ratio, const char* bound) {
    return Target{name, ratio, std::atof(bound + 2), bound[0] == '<'};
}

void print_row(const std::string& label, std::optional<double> dr, std::optional<double> em,
               const char* bound = nullptr, std::vector<Target>* targets = nullptr,
               const std::string& target_name = "") {
    std::optional<double> ratio;
    if (dr && em && *em > 0) ratio = *dr / *em;
    std::string verdict;
    if (bound && ratio) {
        const Target t = make_target(target_name.empty() ? label : target_name, *ratio, bound);
        verdict = std::string(bound) + "  " + (t.met() ? "met" : "NOT met");
        if (targets) targets->push_back(t);
    }
    std::printf("  %-46s %10s %10s %9s  %s\n", label.c_str(), fmt(dr).c_str(), fmt(em).c_str(),
                ratio ? (fmt(ratio, "%.3f") + "x").c_str() : "-", verdict.c_str());
}

double mrays(double rays, double ms) {
    return rays / (ms * 1e3);
}

std::vector<int> parse_every(const std::string& list) {
    std::vector<int> out;
    std::stringstream in(list);
    for (std::string item; std::getline(in, item, ',');) {
        if (item.empty()) continue;
        size_t used = 0;
        int n = 0;
        try {
            n = std::stoi(item, &used);
        } catch (const std::exception&) {
            used = 0;
        }
        if (used != item.size() || n < 2 || n > 100000)
            throw InputError("--every: '" + item +
                             "': expected a whole number of frames, 2 or more");
        out.push_back(n);
    }
    return out;
}

void print_targets(const char* title, const std::vector<Target>& targets) {
    std::printf("  %s:", title);
    for (const Target& t : targets)
        std::printf(" %s %.2fx %s;", t.name.c_str(), t.ratio, t.met() ? "met" : "NOT met");
    std::printf("\n");
}

// Embree's fastest frame over every mode and policy, and its name.
struct BestFrame {
    std::string name;
    double ms;
};

// deformray's tree under the renderer's policies, each against Embree's best policy of the same
// run with single rays (ratio) and over every mode (vs best); the fastest is marked.
void print_policy_table(const std::vector<MaintainedResult>& kept, const PolicyResult& em_single,
                        const BestFrame& em_best, int frames, int runs) {
    if (kept.empty()) return;
    const double em_ms = median(em_single.frame_ms);
    std::printf(
        "  deformray's maintained tree (policy/maintained_tree.h), frame ms = tree maintenance + "
        "trace, mean over %d frames, median of %d runs; ratio to Embree's best with single rays "
        "(%s, %.2f ms), vs best to its best mode (%s, %.2f ms):\n",
        frames, runs, em_single.policy.c_str(), em_ms, em_best.name.c_str(), em_best.ms);
    std::printf("    %-22s %10s %7s %9s %9s\n", "policy", "frame ms", "builds", "ratio", "vs best");
    size_t best = 0;
    for (size_t i = 1; i < kept.size(); ++i)
        if (median(kept[i].frame_ms) < median(kept[best].frame_ms)) best = i;
    for (size_t i = 0; i < kept.size(); ++i) {
        const double ms = median(kept[i].frame_ms);
        std::printf("    %-22s %10.2f %7u %8.3fx %8.3fx%s\n", kept[i].policy.spelling().c_str(), ms,
                    kept[i].builds, em_ms > 0 ? ms / em_ms : 0.0,
                    em_best.ms > 0 ? ms / em_best.ms : 0.0,
                    i == best ? "  <- deformray's best" : "");
    }
}

// ---- Embree at its best ------------------------------------------------------------------------

std::optional<double> median_or_none(const std::vector<double>& v) {
    if (v.empty()) return std::nullopt;  // one frame: nothing is refit
    return median(v);
}

double primary_mrays(const PolicyResult& r, double rays) {
    return mrays(rays, median(r.last_primary_ms));
}

double shadow_mrays(const PolicyResult& r) {
    return mrays(double(r.last_shadow_rays), median(r.last_shadow_ms));
}

// Embree's faster policy under a mode, refit winning ties.
const PolicyResult& best_policy(const EmbreeRun& r) {
    if (r.refit && median(r.refitted.frame_ms) <= median(r.rebuilt.frame_ms)) return r.refitted;
    return r.rebuilt;
}

// One row of the table against Embree at its best: deformray's figure and every mode's.
struct Figure {
    std::string label;
    bool higher_is_better = false;
    const char* bound = nullptr;  // the target, spelled as print_row takes it
    std::optional<double> dr;
    std::vector<std::optional<double>> em;  // per mode, in the runs' order
    std::vector<std::string> em_policy;     // per mode, where the figure is a choice of policy

    // The mode with the best figure; nullopt when no mode has it.
    std::optional<size_t> best() const {
        std::optional<size_t> b;
        for (size_t m = 0; m < em.size(); ++m)
            if (em[m] && (!b || (higher_is_better ? *em[m] > *em[*b] : *em[m] < *em[*b]))) b = m;
        return b;
    }
    std::string best_name(const std::vector<EmbreeRun>& runs) const {
        const std::optional<size_t> b = best();
        if (!b) return "-";
        return runs[*b].mode.name + (em_policy.empty() ? "" : " " + em_policy[*b]);
    }
};

using ModeFigure = std::function<std::optional<double>(const EmbreeRun&)>;

// The figures of the single-ray table, each for every mode.
std::vector<Figure> best_figures(const PolicyResult& drb, const PolicyResult& drf,
                                 double dr_best_frame_ms, const std::vector<EmbreeRun>& runs,
                                 double rays, const MemoryTable* memory) {
    std::vector<Figure> figs;
    auto add = [&](std::string label, bool higher, const char* bound, std::optional<double> dr,
                   const ModeFigure& em) -> Figure& {
        Figure& f = figs.emplace_back(Figure{std::move(label), higher, bound, dr, {}, {}});
        for (const EmbreeRun& r : runs) f.em.push_back(em(r));
        return f;
    };
    // A refit figure of a mode that refits; a mode that does not has none.
    auto refitted = [](std::function<double(const PolicyResult&)> get) -> ModeFigure {
        return [get](const EmbreeRun& r) -> std::optional<double> {
            if (!r.refit) return std::nullopt;
            return get(r.refitted);
        };
    };
    auto frame_ms = [](const PolicyResult& r) { return median(r.frame_ms); };
    auto primary = [rays](const PolicyResult& r) { return primary_mrays(r, rays); };
    // A mode that builds the tree of a mode before it has that mode's build and refit: timing
    // the same build twice and keeping the faster would only pick noise.
    auto owns_tree = [&](const EmbreeRun& r) {
        return std::find_if(runs.begin(), runs.end(),
                            [&](const EmbreeRun& k) { return k.mode.same_tree(r.mode); })
            ->mode.same_as(r.mode);
    };
    add("build ms", false, "<= 1.0", median(drb.build_ms),
        [&](const EmbreeRun& r) -> std::optional<double> {
            if (!owns_tree(r)) return std::nullopt;
            return median(r.rebuilt.build_ms);
        });
    add("refit ms", false, "<= 0.6", median_or_none(drf.refit_ms),
        [&](const EmbreeRun& r) -> std::optional<double> {
            if (!r.refit || !owns_tree(r)) return std::nullopt;
            return median_or_none(r.refitted.refit_ms);
        });
    // Memory per tree, not per ray API: a mode's figure is its least measured scene's (a HIGH
    // mode's rebuilt scene; a MEDIUM mode's rebuilt or refit scene); robust scenes are not
    // measured.
    if (memory)
        add("peak bytes/triangle", false, nullptr, memory->peak("deformray"),
            [&](const EmbreeRun& r) -> std::optional<double> {
                if (!owns_tree(r) || r.mode.robust) return std::nullopt;
                if (r.mode.high) return memory->peak("embree-high");
                return std::min(memory->peak("embree-medium"), memory->peak("embree-refit"));
            });
    add("primary Mrays/s, rebuilt tree", true, ">= 1.0", primary(drb),
        [&](const EmbreeRun& r) { return primary(r.rebuilt); });
    add("shadow Mrays/s, rebuilt tree", true, ">= 1.0", shadow_mrays(drb),
        [](const EmbreeRun& r) { return shadow_mrays(r.rebuilt); });
    add("primary Mrays/s, refit tree", true, ">= 1.0", primary(drf), refitted(primary));
    add("shadow Mrays/s, refit tree", true, ">= 1.0", shadow_mrays(drf), refitted(shadow_mrays));
    add("frame ms, refit only", false, nullptr, frame_ms(drf), refitted(frame_ms));
    add("frame ms, rebuild every frame", false, nullptr, frame_ms(drb),
        [&](const EmbreeRun& r) { return frame_ms(r.rebuilt); });
    Figure& best = add("frame ms, best policy", false, "<= 0.8", dr_best_frame_ms,
                       [&](const EmbreeRun& r) { return frame_ms(best_policy(r)); });
    for (const EmbreeRun& r : runs) best.em_policy.push_back(best_policy(r).policy);
    return figs;
}

// The robust mode that differs from plain single rays in nothing else, else any robust one.
std::optional<size_t> fair_mode(const std::vector<EmbreeRun>& runs) {
    std::optional<size_t> any;
    for (size_t m = 0; m < runs.size(); ++m) {
        const EmbreeMode& k = runs[m].mode;
        if (!k.robust) continue;
        if (!k.high && !k.packets()) return m;
        if (!any) any = m;
    }
    return any;
}

std::string times(std::optional<double> ratio) {
    return ratio ? fmt(ratio, "%.3f") + "x" : "-";
}

std::optional<double> ratio_of(std::optional<double> dr, std::optional<double> em) {
    if (dr && em && *em > 0) return *dr / *em;
    return std::nullopt;
}

// One row per figure, a column per mode, then the best mode, deformray / it, deformray / the
// robust mode, and the target judged against the best.
void print_best_table(const std::vector<Figure>& figs, const std::vector<EmbreeRun>& runs,
                      std::vector<Target>& targets) {
    int label_w = 6, best_w = 11;
    for (const Figure& f : figs) {
        label_w = std::max(label_w, int(f.label.size()));
        best_w = std::max(best_w, int(f.best_name(runs).size()));
    }
    const std::optional<size_t> fair = fair_mode(runs);
    std::printf(
        "  against Embree at its best: ratio = deformray / each figure's best Embree mode%s\n",
        fair ? (", vs fair = deformray / " + runs[*fair].mode.name +
                " (the fair comparison for deformray's watertight triangle test)")
                   .c_str()
             : "");
    std::printf("    %-*s %10s", label_w, "figure", "deformray");
    for (const EmbreeRun& r : runs)
        std::printf(" %*s", std::max(9, int(r.mode.name.size())), r.mode.name.c_str());
    std::printf("  %-*s %9s %9s  %s\n", best_w, "best Embree", "ratio", "vs fair", "target");
    for (const Figure& f : figs) {
        std::printf("    %-*s %10s", label_w, f.label.c_str(), fmt(f.dr).c_str());
        for (size_t m = 0; m < runs.size(); ++m)
            std::printf(" %*s", std::max(9, int(runs[m].mode.name.size())), fmt(f.em[m]).c_str());
        const std::optional<size_t> b = f.best();
        const std::optional<double> ratio = ratio_of(f.dr, b ? f.em[*b] : std::nullopt);
        const std::optional<double> vs_fair = ratio_of(f.dr, fair ? f.em[*fair] : std::nullopt);
        std::string verdict;
        if (f.bound && ratio) {
            const Target t = make_target(f.label, *ratio, f.bound);
            verdict = std::string(f.bound) + "  " + (t.met() ? "met" : "NOT met");
            targets.push_back(t);
        }
        std::printf("  %-*s %9s %9s  %s\n", best_w, f.best_name(runs).c_str(), times(ratio).c_str(),
                    times(vs_fair).c_str(), verdict.c_str());
    }
}

// Which packet mode traced each throughput figure fastest (packet8 rows against packet16 tiles).
void print_fastest_packets(const std::vector<Figure>& figs, const std::vector<EmbreeRun>& runs) {
    std::string line;
    for (const Figure& f : figs) {
        if (!f.higher_is_better) continue;
        std::optional<size_t> b;
        for (size_t m = 0; m < runs.size(); ++m)
            if (runs[m].mode.packets() && f.em[m] && (!b || *f.em[m] > *f.em[*b])) b = m;
        if (b) line += " " + f.label + ": " + runs[*b].mode.name + " (" + fmt(f.em[*b]) + ");";
    }
    if (!line.empty()) std::printf("  fastest Embree packets:%s\n", line.c_str());
}

std::string percent(double p) {
    return fmt(p, "%.4f") + "%";
}

// Packets must find what single rays find on the same tree: the same hit or miss and the same
// triangle on all but a hundredth of a percent of pixels (ties between triangles at one distance
// may go either way), and the same shadows.
constexpr double kSamePercent = 99.99;

bool same_hits(const Agreement& g) {
    return g.same_prim_percent() >= kSamePercent && g.shadow_percent() >= kSamePercent;
}

// A packet mode against the single-ray mode on the same tree. Returns false on a mismatch.
bool check_packets(const EmbreeRun& r, const EmbreeRun& ref, std::string& line) {
    const Agreement b = compare(ref.rebuilt.recorded, r.rebuilt.recorded);
    bool ok = same_hits(b);
    line += "; vs " + ref.mode.name + " on the same tree, same hit/miss and triangle: rebuilt " +
            percent(b.same_prim_percent()) + " (shadows " + percent(b.shadow_percent()) + ")";
    if (r.refit && ref.refit) {
        const Agreement f = compare(ref.refitted.recorded, r.refitted.recorded);
        ok = ok && same_hits(f);
        line += ", refit " + percent(f.same_prim_percent()) + " (shadows " +
                percent(f.shadow_percent()) + ")";
    }
    line += ok ? " ok" : " MISMATCH";
    return ok;
}

// Every mode but plain single rays against deformray, as the single-ray engine is checked; packet
// modes also against single rays on the same tree. Returns false if a packet engine mismatches.
bool check_modes(const std::vector<EmbreeRun>& runs, const PolicyResult& drb,
                 const PolicyResult& drf) {
    bool ok = true;
    for (size_t m = 1; m < runs.size(); ++m) {
        const EmbreeRun& r = runs[m];
        const Agreement b = compare(drb.recorded, r.rebuilt.recorded);
        bool agree = b.percent() > 99.9;
        std::string line = "  Embree " + r.mode.name +
                           " vs deformray (hit/miss, t within 1e-4): " + "rebuilt " +
                           percent(b.percent());
        if (r.refit) {
            const Agreement f = compare(drf.recorded, r.refitted.recorded);
            agree = agree && f.percent() > 99.9;
            line += ", refit " + percent(f.percent());
        }
        line += agree ? " ok" : " BELOW 99.9%";
        for (const EmbreeRun& ref : runs)
            if (r.mode.packets() && !ref.mode.packets() && ref.mode.same_tree(r.mode)) {
                ok = check_packets(r, ref, line) && ok;
                break;
            }
        std::printf("%s\n", line.c_str());
    }
    return ok;
}

int run_workload(const EmbreeArgs& a, EmbreeDevice& device, const std::vector<EmbreeMode>& modes,
                 const std::string& name, const MemoryTable* memory) {
    Stopwatch setup_clock;
    Workload w = make_workload(name, a.mesh, a.subdiv);
    Setup s{w, Camera(w, a.resolution), Shadow{}, a.frames, {}, true, a.trace_repeats};
    s.shadow.offset = 1e-4f * w.diag;
    const int samples = a.rebuild_frames <= 0 || a.rebuild_frames >= a.frames
                            ? a.frames
                            : std::max(2, a.rebuild_frames);
    s.sample_rebuild = samples < a.frames;
    std::string frames_list;
    for (int i = 0; i < samples; ++i) {
        const int f =
            samples == 1 ? 0 : int(std::lround(double(i) * (a.frames - 1) / (samples - 1)));
        if (std::find(s.sample_frames.begin(), s.sample_frames.end(), f) == s.sample_frames.end())
            s.sample_frames.push_back(f);
    }
    for (int f : s.sample_frames)
        frames_list += (frames_list.empty() ? "" : ",") + std::to_string(f);
    const double rays = double(a.resolution) * a.resolution;
    std::printf(
        "\nworkload %s: %s\n  %zu triangles, %zu vertices, diag %.4g; %d frames, %dx%d "
        "primary rays + 1 shadow ray per hit; set up in %.1f s\n",
        w.name.c_str(), w.description.c_str(), w.mesh.triangle_count(), w.mesh.vertex_count(),
        double(w.diag), a.frames, a.resolution, a.resolution, setup_clock.ms() / 1e3);
    std::fflush(stdout);

    // deformray: refit, rebuild and every:N; Embree: refit and rebuild under every mode.
    std::vector<int> dr_policies{0, 1};
    for (int n : parse_every(a.every))
        if (n < a.frames) dr_policies.push_back(n);
    DeformrayEngine dr_engine(w.mesh, a.options, a.occluder_cache, a.packets);
    std::vector<EmbreeRun> em = make_embree_runs(modes, device, w.mesh);

    PolicyEngine maintained(w, a.frames, a.options, a.occluder_cache, a.packets);
    std::vector<MaintainedResult> kept;
    for (const RebuildPolicy& p : parse_policy_list(a.policies)) kept.push_back({p, {}, 0});

    std::vector<PolicyResult> dr_results(dr_policies.size());
    for (size_t p = 0; p < dr_policies.size(); ++p)
        dr_results[p].policy = policy_name(dr_policies[p]);

    Stopwatch run_clock;
    for (int run = 0; run < a.runs; ++run) {
        const bool record = run == a.runs - 1;
        for (size_t p = 0; p < dr_policies.size(); ++p) {
            run_sequence(dr_engine, dr_policies[p], s, record && p < 2, dr_results[p]);
            if (run == a.runs - 1) dr_results[p].last_tree = compute_metrics(dr_engine.tree());
        }
        dr_engine.reset();
        for (MaintainedResult& k : kept) run_policy_sequence(maintained, s, k);
        maintained.reset();
        run_embree_modes(em, s, record);
    }
    const PolicyResult& drf = dr_results[0];
    const PolicyResult& drb = dr_results[1];
    const PolicyResult& emf = em[0].refitted;  // plain single rays: the single-ray table
    const PolicyResult& emb = em[0].rebuilt;
    const double shadow_rays_dr_b = double(drb.last_shadow_rays);
    const double shadow_rays_dr_f = double(drf.last_shadow_rays);
    const double shadow_rays_em_b = double(emb.last_shadow_rays);
    const double shadow_rays_em_f = double(emf.last_shadow_rays);

    std::printf(
        "  (%d runs in %.1f s; medians over runs, Mrays/s over %d passes per run; ratio = "
        "deformray / Embree; sample frames %s: rebuild-every-frame %s, engines compared)\n",
        a.runs, run_clock.ms() / 1e3, a.trace_repeats, frames_list.c_str(),
        s.sample_rebuild ? "timed on these alone (its frames are independent)"
                         : "timed on every frame");
    std::printf("  %-46s %10s %10s %9s  %s\n", "figure", "deformray", "Embree", "ratio", "target");
    std::vector<Target> targets;
    print_row("build ms (SAH | MEDIUM)", median(drb.build_ms), median(emb.build_ms), "<= 1.0",
              &targets, "SAH build");
    print_row("refit ms (refit | DYNAMIC LOW scene, REFIT)", median_or_none(drf.refit_ms),
              median_or_none(emf.refit_ms), "<= 0.6", &targets, "refit");
    print_row("first build ms of the refit sequence", median(drf.build_ms), median(emf.build_ms));
    print_row("  of deformray's build: trace tree (collapse, packets) ms",
              median(dr_engine.trace_tree_ms), std::nullopt);
    if (memory) {
        print_row("peak bytes/triangle (engine | MEDIUM scene)", memory->peak("deformray"),
                  memory->peak("embree-medium"));
        print_row("peak bytes/triangle (engine | refit scene)", memory->peak("deformray"),
                  memory->peak("embree-refit"));
    }
    const int last = a.frames - 1;
    const std::string lf = " (frame " + std::to_string(last) + ")";
    print_row("primary Mrays/s, rebuilt tree" + lf, mrays(rays, median(drb.last_primary_ms)),
              mrays(rays, median(emb.last_primary_ms)), ">= 1.0", &targets,
              "primary throughput, rebuilt tree");
    print_row("shadow Mrays/s, rebuilt tree" + lf,
              mrays(shadow_rays_dr_b, median(drb.last_shadow_ms)),
              mrays(shadow_rays_em_b, median(emb.last_shadow_ms)), ">= 1.0", &targets,
              "shadow throughput, rebuilt tree");
    print_row("primary Mrays/s, refit tree" + lf, mrays(rays, median(drf.last_primary_ms)),
              mrays(rays, median(emf.last_primary_ms)), ">= 1.0", &targets,
              "primary throughput, refit tree");
    print_row("shadow Mrays/s, refit tree" + lf,
              mrays(shadow_rays_dr_f, median(drf.last_shadow_ms)),
              mrays(shadow_rays_em_f, median(emf.last_shadow_ms)), ">= 1.0", &targets,
              "shadow throughput, refit tree");
    print_row("frame ms, refit only", median(drf.frame_ms), median(emf.frame_ms));
    print_row(s.sample_rebuild ? "frame ms, rebuild every frame (sample frames)"
                               : "frame ms, rebuild every frame",
              median(drb.frame_ms), median(emb.frame_ms));
    for (size_t p = 2; p < dr_results.size(); ++p)
        print_row("frame ms, " + dr_results[p].policy, median(dr_results[p].frame_ms),
                  std::nullopt);
    size_t best_dr = 0;
    for (size_t p = 1; p < dr_results.size(); ++p)
        if (median(dr_results[p].frame_ms) < median(dr_results[best_dr].frame_ms)) best_dr = p;
    const PolicyResult& em_best = best_policy(em[0]);
    print_row("frame ms, best policy (" + dr_results[best_dr].policy + " | " + em_best.policy + ")",
              median(dr_results[best_dr].frame_ms), median(em_best.frame_ms), "<= 0.8", &targets,
              "best-policy frame");

    // Work per primary ray and tree cost: what degrades as a refit tree ages.
    const TreeMetrics& mb = *drb.last_tree;
    const TreeMetrics& mf = *drf.last_tree;
    std::printf(
        "  deformray at frame %d: rebuilt tree SAH cost %.2f, %.1f boxes + %.2f tris per "
        "primary ray; refit tree SAH cost %.2f, %.1f boxes + %.2f tris per primary ray\n",
        last, mb.sah_cost, double(drb.last_work.box_tests) / rays,
        double(drb.last_work.tri_tests) / rays, mf.sah_cost, double(drf.last_work.box_tests) / rays,
        double(drf.last_work.tri_tests) / rays);
    auto per_shadow_ray = [](const PolicyResult& r, uint64_t TraceCounters::*field) {
        return r.last_shadow_rays ? double(r.last_shadow_work.*field) / double(r.last_shadow_rays)
                                  : 0.0;
    };
    std::printf(
        "  deformray shadow rays at frame %d: rebuilt tree %.1f boxes + %.2f tris per ray; refit "
        "tree %.1f boxes + %.2f tris per ray\n",
        last, per_shadow_ray(drb, &TraceCounters::box_tests),
        per_shadow_ray(drb, &TraceCounters::tri_tests),
        per_shadow_ray(drf, &TraceCounters::box_tests),
        per_shadow_ray(drf, &TraceCounters::tri_tests));
    std::printf("  primary hits at frame %d: %.1f%% of pixels (shadow rays: %llu)\n", last,
                100.0 * shadow_rays_dr_b / rays,
                static_cast<unsigned long long>(drb.last_shadow_rays));

    // Correctness, over frames recorded in the last run.
    const Agreement rebuilt = compare(drb.recorded, emb.recorded);
    const Agreement refitted = compare(drf.recorded, emf.recorded);
    const Agreement self = compare(drf.recorded, drb.recorded);
    auto verdict = [](const Agreement& g) { return g.percent() > 99.9 ? "ok" : "BELOW 99.9%"; };
    std::printf(
        "  primary hit/miss agreement deformray vs Embree (t within 1e-4 relative), sample "
        "frames %s: rebuilt trees %.4f%% (%s), refit trees %.4f%% (%s) of %llu pixels\n",
        frames_list.c_str(), rebuilt.percent(), verdict(rebuilt), refitted.percent(),
        verdict(refitted), static_cast<unsigned long long>(rebuilt.pixels));
    std::printf(
        "  shadow agreement where the hits agree: rebuilt %.4f%%, refit %.4f%%; "
        "deformray refit vs rebuilt tree: %.4f%% of pixels identical (hit, t, shadow)\n",
        rebuilt.shadow_percent(), refitted.shadow_percent(), self.identical_percent());
    print_targets("targets", targets);
    const std::vector<Figure> figs =
        best_figures(drb, drf, median(dr_results[best_dr].frame_ms), em, rays, memory);
    std::vector<Target> best_targets;
    print_best_table(figs, em, best_targets);
    print_targets("targets against Embree's best", best_targets);
    print_fastest_packets(figs, em);
    const bool packets_ok = check_modes(em, drb, drf);
    const Figure& best_frame = figs.back();
    print_policy_table(kept, em_best,
                       {best_frame.best_name(em), *best_frame.em[*best_frame.best()]}, a.frames,
                       a.runs);
    std::fflush(stdout);
    return packets_ok ? 0 : 3;
}

}  // namespace

void add_embree_flags(CLI::App& app, EmbreeArgs& a) {
    app.add_option(
           "--workload", a.workload,
           "w1 | explode | twist | explode-1m | twist-1m | all (comma-separated list allowed)")
        ->capture_default_str();
    app.add_option("--mesh", a.mesh, "source mesh of the workloads")->capture_default_str();
    app.add_option("--subdiv", a.subdiv,
                   "Loop subdivision steps (-1: the workload's own, w1 2, explode 1, twist 1, "
                   "explode-1m and twist-1m those nearest a million triangles)")
        ->check(CLI::Range(-1, 4))
        ->capture_default_str();
    app.add_option("--runs", a.runs, "runs of every sequence; each figure is their median")
        ->check(CLI::Range(1, 1000))
        ->capture_default_str();
    app.add_option("--threads", a.threads, "worker threads of both engines (0: every core)")
        ->check(CLI::Range(0, 4096))
        ->capture_default_str();
    app.add_option("--frames", a.frames, "frames F of the animation")
        ->check(CLI::Range(1, 10000))
        ->capture_default_str();
    app.add_option("--res,--resolution", a.resolution, "pixels per image side")
        ->check(CLI::Range(1, 16384))
        ->capture_default_str();
    app.add_option("--every", a.every, "deformray's every:N policies, comma-separated")
        ->capture_default_str();
    app.add_option("--policies", a.policies,
                   "deformray's maintained-tree policies, comma-separated (see --policy of the "
                   "renderer)")
        ->capture_default_str();
    app.add_option("--rebuild-frames", a.rebuild_frames,
                   "evenly spaced frames (0 to F-1) that rebuild-every-frame is timed on and the "
                   "engines are compared on (0: every frame)")
        ->check(CLI::Range(0, 10000))
        ->capture_default_str();
    app.add_option("--trace-repeats", a.trace_repeats,
                   "passes over the last frame per run for the throughput figures")
        ->check(CLI::Range(1, 100))
        ->capture_default_str();
    app.add_option("--leaf-size", a.options.leaf_size, "deformray: most triangles per leaf")
        ->capture_default_str();
    app.add_option("--bins", a.options.sah_bins, "deformray: SAH bins per axis")
        ->capture_default_str();
    app.add_flag("!--no-occluder-cache", a.occluder_cache,
                 "deformray: shadow rays without the leaf that blocked the thread's last one");
    app.add_flag("!--no-packets", a.packets,
                 "deformray: primary and shadow rays one by one, not in packets of 4x2 "
                 "pixels");
    app.add_option("--embree-modes", a.embree_modes,
                   "Embree's columns, comma-separated, each a ray API (single, packet8: rows of 8, "
                   "packet16: 4x4 tiles) and any of high (rebuilt trees at HIGH), robust "
                   "(RTC_SCENE_FLAG_ROBUST), coherent (packets' context flag), joined by +; "
                   "single always runs")
        ->capture_default_str();
    app.add_option("--isa", a.isa,
                   "both engines' instruction set: Embree's device isa= and deformray's kernels, "
                   "over --simd (auto: Embree's best, deformray's as --simd picks)")
        ->check(CLI::IsMember(simd_isa_names()))
        ->capture_default_str();
    app.add_flag("!--no-memory", a.memory,
                 "no table of peak memory per triangle (each engine measured in a child process "
                 "of its own)");
    app.add_flag("--memory-only", a.memory_only,
                 "the memory tables alone, without the timed comparison");
    app.add_option("--memory-mesh", a.memory_mesh,
                   "also the memory table of procedural tori of these triangle counts, "
                   "comma-separated (e.g. 10M), after the workloads'");
    app.add_option("--memory-policy", a.memory_policy,
                   "the policy of the memory table's MaintainedTree row (see --policies)")
        ->capture_default_str();
    app.add_flag("--blur", a.blur,
                 "motion blur: the workloads over a half-frame shutter, 2 time steps, against "
                 "Embree's motion blur");
    app.add_option("--memory-child", a.memory_child)
        ->check(CLI::IsMember(memory_engines()))
        ->group("");
}

namespace {

std::vector<std::string> parse_workloads(const std::string& list) {
    std::vector<std::string> names;
    std::stringstream in(list);
    for (std::string item; std::getline(in, item, ',');) {
        if (item == "all")
            names.insert(names.end(), workload_names().begin(), workload_names().end());
        else if (std::find(workload_names().begin(), workload_names().end(), item) !=
                 workload_names().end())
            names.push_back(item);
        else
            throw InputError("--workload: '" + item +
                             "': expected w1, explode, twist, explode-1m, twist-1m or all");
    }
    if (names.empty()) throw InputError("--workload: empty list");
    return names;
}

// --memory-mesh's counts as the memory children's workload names (torus-N).
std::vector<std::string> parse_memory_meshes(const std::string& list) {
    std::vector<std::string> names;
    std::stringstream in(list);
    for (std::string item; std::getline(in, item, ',');)
        names.push_back("torus-" + std::to_string(parse_count(item, "--memory-mesh")));
    return names;
}

// Embree's isa= takes the names deformray's --simd does (sse2, avx2, avx512); auto: empty.
std::string apply_isa(const std::string& name) {
    if (name == "auto") return "";
    const SimdIsa isa = *parse_simd_isa(name);
    if (!cpu_supports(isa)) throw InputError("--isa " + name + ": this CPU does not run it");
    set_trace_isa(isa);
    return name;
}

// Per workload: the memory children first (nothing else runs meanwhile), then the timed
// comparison with their figures as rows, then the memory tables; then --memory-mesh's tori.
int run_all(const EmbreeArgs& a, EmbreeDevice& device, const std::vector<EmbreeMode>& modes,
            const std::vector<std::string>& names, const std::vector<std::string>& meshes) {
    int status = 0;
    for (const std::string& n : names) {
        std::optional<MemoryTable> memory;
        if (a.memory) memory = measure_memory(a, n);
        if (!a.memory_only)
            status =
                std::max(status, run_workload(a, device, modes, n, memory ? &*memory : nullptr));
        if (memory) print_memory(*memory);
    }
    for (const std::string& m : meshes) print_memory(measure_memory(a, m));
    return status;
}

}  // namespace

int run_embree_bench(const EmbreeArgs& a) {
    check_build_options(a.options);
    const std::string embree_isa = apply_isa(a.isa);
    std::unique_ptr<tbb::global_control> limit;
    if (a.threads > 0)
        limit = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                      size_t(a.threads));
    if (!a.memory_child.empty()) return run_memory_child(a, embree_isa);
    const std::vector<std::string> names = parse_workloads(a.workload);
    if (a.blur) return run_blur_bench(a, embree_isa, names);
    const std::vector<std::string> meshes = parse_memory_meshes(a.memory_mesh);
    parse_every(a.every);
    parse_policy_list(a.policies);
    if (parse_policy_list(a.memory_policy).size() != 1)
        throw InputError("--memory-policy: '" + a.memory_policy + "': expected one policy");
    const std::vector<EmbreeMode> modes = parse_embree_modes(a.embree_modes);
    std::string modes_list;
    for (const EmbreeMode& m : modes) modes_list += (modes_list.empty() ? "" : ",") + m.name;

    const size_t threads =
        tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism);
    EmbreeDevice device(a.threads, embree_isa);
    std::printf(
        "deformray-bench embree: %zu threads (machine: %u cores), Embree %s (isa %s; modes %s), "
        "deformray %s traversal (primary %s, shadow rays %s), %s leaf size %d, %d bins; %s\n",
        threads, std::thread::hardware_concurrency(), RTC_VERSION_STRING,
        embree_isa.empty() ? "auto" : embree_isa.c_str(), modes_list.c_str(),
        to_string(trace_isa()),
        a.packets ? "and shadow rays in packets of 4x2 pixels" : "and shadow rays one by one",
        a.occluder_cache ? "with an occluder cache" : "without the occluder cache",
        to_string(a.options.strategy), a.options.leaf_size, a.options.sah_bins,
        a.memory_only ? "memory tables only"
                      : ("median of " + std::to_string(a.runs) + " runs").c_str());
    std::fflush(stdout);
    int status = 0;
    try {
        status = run_all(a, device, modes, names, meshes);
    } catch (const MemoryChildError& e) {
        std::fprintf(stderr, "deformray-bench embree: %s\n", e.what());
        return 4;
    }
    if (status != 0)
        std::fprintf(stderr,
                     "deformray-bench embree: an Embree packet engine found other hits than its "
                     "single rays (MISMATCH above)\n");
    return status;
}

}  // namespace dr::bench
