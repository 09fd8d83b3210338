#include "app/frame_loop.h"

#include <algorithm>
#include <cstdio>

#include "base/stopwatch.h"
#include "scene/frame_update.h"

namespace dr::app {

namespace {

FrameStats frame_row(int frame, const TreeFrameStats& t, double render_ms,
                     const RenderCounters& c) {
    FrameStats r;
    r.frame = frame;
    r.action = t.rebuilds > 0 ? "build" : "refit";
    r.rebuilds = t.rebuilds;
    r.refits = t.refits;
    r.topology_changes = t.topology_changes;
    r.rotations = t.rotations;
    r.subtrees_rebuilt = t.subtrees_rebuilt;
    r.subtree_prims = t.subtree_prims;
    r.deform_ms = t.deform_ms;
    r.build_ms = t.build_ms;
    r.refit_ms = t.refit_ms;
    r.render_ms = render_ms;
    r.rays = c.rays();
    r.rays_per_s = render_ms > 0 ? double(c.rays()) / (render_ms * 1e-3) : 0;
    const double n = double(std::max<uint64_t>(c.rays(), 1));
    r.box_tests_per_ray = double(c.primary.box_tests + c.shadow.box_tests) / n;
    r.tri_tests_per_ray = double(c.primary.tri_tests + c.shadow.tri_tests) / n;
    r.sah_cost = t.sah_cost;
    r.volume = t.volume;
    r.sah_ratio = t.sah_ratio;
    r.volume_ratio = t.volume_ratio;
    return r;
}

}  // namespace

void LoopTotals::add(const FrameStats& row) {
    ++frames;
    rebuilds += row.rebuilds;
    refits += row.refits;
    build_ms += row.build_ms;
    refit_ms += row.refit_ms;
    render_ms += row.render_ms;
    rays += row.rays;
    box_tests += uint64_t(row.box_tests_per_ray * double(row.rays) + 0.5);
    tri_tests += uint64_t(row.tri_tests_per_ray * double(row.rays) + 0.5);
    sah_ratio_sum += row.sah_ratio;
}

LoopTotals run_frames(Sequence& seq, const RebuildPolicy& policy, const std::vector<int>& frames,
                      const LoopOptions& options,
                      const std::function<void(const FrameOutput&)>& on_frame) {
    const SequenceSettings& s = seq.settings;
    LoopTotals totals;
    Stopwatch wall;
    std::vector<float> cost;
    FramesAhead ahead(s.first_frame, s.last_frame(),
                      [&s](int64_t frame) { return s.time_of(int(frame)); });
    if (!frames.empty()) ahead.render_end = *std::max_element(frames.begin(), frames.end());
    for (size_t i = 0; i < frames.size(); ++i) {
        if (options.stop_requested && options.stop_requested()) {
            totals.stopped = true;
            break;
        }
        const int frame = frames[i];
        Stopwatch frame_clock;
        const TreeFrameStats tree =
            update_scene(seq.scene, frame, s.time_of(frame), policy, s.build, &ahead);
        if (options.after_update) options.after_update(seq.scene);
        RenderCounters counters;
        const RenderSettings rs{s.width, s.height, s.samples, uint32_t(frame)};
        Stopwatch render_clock;
        const Image image =
            render_frame(seq.scene, rs, counters, options.cost_aov ? &cost : nullptr);
        const double render_ms = render_clock.ms();
        const FrameStats row = frame_row(frame, tree, render_ms, counters);
        record_render_cost(seq.scene, render_ms, counters.frame_work());
        on_frame({frame, image, options.cost_aov ? &cost : nullptr, row});
        totals.add(row);
        if (options.progress) {
            const double per = wall.ms() / double(i + 1);
            std::fprintf(stderr, "\rframe %zu/%zu (%d)  %.0f ms/frame  ETA %.1f s   ", i + 1,
                         frames.size(), frame, frame_clock.ms(),
                         per * double(frames.size() - i - 1) * 1e-3);
        }
    }
    if (options.progress) std::fputc('\n', stderr);
    totals.wall_ms = wall.ms();
    return totals;
}

void print_totals(const LoopTotals& t, const std::string& policy) {
    const double n = double(std::max<uint64_t>(t.rays, 1));
    std::fprintf(stderr,
                 "rendered %d frames (policy %s): %u rebuilds, %u refits; build %.3f s, refit "
                 "%.3f s, render %.3f s, wall %.3f s; %.2f Mrays/s; %.1f box and %.1f triangle "
                 "tests per ray\n",
                 t.frames, policy.c_str(), t.rebuilds, t.refits, t.build_ms * 1e-3,
                 t.refit_ms * 1e-3, t.render_ms * 1e-3, t.wall_ms * 1e-3,
                 t.render_ms > 0 ? double(t.rays) / (t.render_ms * 1e3) : 0.0,
                 double(t.box_tests) / n, double(t.tri_tests) / n);
}

}  // namespace dr::app
