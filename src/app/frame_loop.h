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

struct FrameRange {
    int first, last;
    int count() const { return last - first + 1; }
};

// "A:B" (inclusive) or "A", checked against the sequence's frames; empty means all of them.
FrameRange parse_frames(const std::string& text, const SequenceSettings& s);

// The flags that override a sequence file's settings, shared by the commands that render it.
struct SettingsFlags {
    std::string pattern, policy, resolution;  // -o, --policy, --resolution WxH
    int samples = 0;                          // --samples; 0 keeps the file's
    void apply(SequenceSettings& s) const;    // throws InputError for a bad --resolution
};

// Throws InputError naming `flag` unless `range` splits into n non-empty chunks.
void check_chunk_count(const std::string& flag, int n, FrameRange range);
// "K/N": the K-th of N contiguous chunks of `range` (K counts from 0, like Slurm array task ids),
// chunk sizes differing by at most one frame. Throws InputError unless 0 <= K < N <= frames.
FrameRange parse_chunk(const std::string& text, FrameRange range);
// Chunk k of n of `range` (0 <= k < n <= range.count()).
FrameRange chunk_range(FrameRange range, int k, int n);
// Sorted numbers as runs, e.g. {1,2,3,7} gives "1<sep>3,7" (Slurm's --array wants sep '-').
std::string list_ranges(const std::vector<int>& sorted, char sep);
// "WxH" into the settings; empty leaves them.
void apply_resolution(const std::string& text, SequenceSettings& s);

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
