#pragma once
// Per-frame statistics (the seed's internal timers for tree creation and render, per frame),
// written as CSV or JSON by the file's extension.
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

namespace dr {

struct FrameStats {
    int frame = 0;
    std::string action;  // "build" when any tree was rebuilt this frame, else "refit"
    uint32_t rebuilds = 0, refits = 0, topology_changes = 0;
    uint32_t rotations = 0, subtrees_rebuilt = 0, subtree_prims = 0;  // repairs of refit trees
    double deform_ms = 0, build_ms = 0, refit_ms = 0, render_ms = 0;
    uint64_t rays = 0;
    double rays_per_s = 0, box_tests_per_ray = 0, tri_tests_per_ray = 0;
    double sah_cost = 0, volume = 0, sah_ratio = 1, volume_ratio = 1;
};

// `text` as a JSON string literal, quotes included.
std::string json_quote(const std::string& text);

class StatsWriter {
  public:
    // Opens `path` (.csv or .json; anything else is an InputError). CSV rows are flushed as they
    // come; JSON is written whole by close().
    explicit StatsWriter(const std::string& path);
    ~StatsWriter();
    StatsWriter(const StatsWriter&) = delete;
    StatsWriter& operator=(const StatsWriter&) = delete;
    // Both throw OutputError when the file cannot be written (a full disk).
    void add(const FrameStats& row);
    void close();

  private:
    [[noreturn]] void fail_write();

    std::string path_;
    bool json_ = false;
    std::FILE* file_ = nullptr;
    std::vector<FrameStats> rows_;
};

}  // namespace dr
