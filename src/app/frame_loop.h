#pragma once
// The animation loop shared by `render` and `sweep`: per frame, update the scene's trees under a
// policy, render, then hand the image and its statistics row to the caller.
#include <functional>
#include <string>
#include <vector>

#include "io/sequence.h"
#include "io/stats.h"
#include "policy/policy.h"
#include "render/render.h"

namespace dr::app {

struct LoopTotals {
    int frames = 0;
    uint32_t rebuilds = 0, refits = 0;
    double build_ms = 0, refit_ms = 0, render_ms = 0, wall_ms = 0;
    uint64_t rays = 0, box_tests = 0, tri_tests = 0;
    double sah_ratio_sum = 0;
    bool stopped = false;  // LoopOptions::stop_requested ended the loop before the last frame
    void add(const FrameStats& row);
    double total_ms() const { return build_ms + refit_ms + render_ms; }
};

struct FrameOutput {
    int frame;
    const Image& image;
    const std::vector<float>* cost;  // per-pixel tests when asked for
    const FrameStats& row;
};

struct LoopOptions {
    bool cost_aov = false;
    bool progress = false;  // a progress line on stderr
    // Runs after the trees are updated, before rendering: the sweep's test hook.
    std::function<void(Scene&)> after_update;
    // Asked before each frame; true ends the loop there (an interrupt), so no frame is cut short.
    std::function<bool()> stop_requested;
};

LoopTotals run_frames(Sequence& seq, const RebuildPolicy& policy, const std::vector<int>& frames,
                      const LoopOptions& options,
                      const std::function<void(const FrameOutput&)>& on_frame);

void print_totals(const LoopTotals& t, const std::string& policy);

}  // namespace dr::app
