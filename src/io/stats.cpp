#include "io/stats.h"

#include <filesystem>

#include "geom/mesh.h"

namespace dr {

namespace {

const char* kCsvHeader =
    "frame,action,rebuilds,refits,deform_ms,build_ms,refit_ms,render_ms,rays,rays_per_s,"
    "box_tests_per_ray,tri_tests_per_ray,sah_cost,volume,sah_ratio,volume_ratio\n";

void write_csv_row(std::FILE* f, const FrameStats& r) {
    std::fprintf(f, "%d,%s,%u,%u,%.4f,%.4f,%.4f,%.4f,%llu,%.1f,%.3f,%.3f,%.6g,%.6g,%.6f,%.6f\n",
                 r.frame, r.action.c_str(), r.rebuilds, r.refits, r.deform_ms, r.build_ms,
                 r.refit_ms, r.render_ms, (unsigned long long)r.rays, r.rays_per_s,
                 r.box_tests_per_ray, r.tri_tests_per_ray, r.sah_cost, r.volume, r.sah_ratio,
                 r.volume_ratio);
}

void write_json_row(std::FILE* f, const FrameStats& r, bool last) {
    std::fprintf(
        f,
        "  {\"frame\": %d, \"action\": \"%s\", \"rebuilds\": %u, \"refits\": %u, "
        "\"deform_ms\": %.4f, \"build_ms\": %.4f, \"refit_ms\": %.4f, \"render_ms\": %.4f, "
        "\"rays\": %llu, \"rays_per_s\": %.1f, \"box_tests_per_ray\": %.3f, "
        "\"tri_tests_per_ray\": %.3f, \"sah_cost\": %.6g, \"volume\": %.6g, "
        "\"sah_ratio\": %.6f, \"volume_ratio\": %.6f}%s\n",
        r.frame, r.action.c_str(), r.rebuilds, r.refits, r.deform_ms, r.build_ms, r.refit_ms,
        r.render_ms, (unsigned long long)r.rays, r.rays_per_s, r.box_tests_per_ray,
        r.tri_tests_per_ray, r.sah_cost, r.volume, r.sah_ratio, r.volume_ratio, last ? "" : ",");
}

}  // namespace

StatsWriter::StatsWriter(const std::string& path) : path_(path) {
    const std::string ext = std::filesystem::path(path).extension().string();
    if (ext != ".csv" && ext != ".json")
        throw InputError("--stats " + path + ": expected a .csv or .json file name");
    json_ = ext == ".json";
    file_ = std::fopen(path.c_str(), "w");
    if (!file_) throw InputError("--stats " + path + ": cannot be opened for writing");
    if (!json_) {
        std::fputs(kCsvHeader, file_);
        std::fflush(file_);
    }
}

StatsWriter::~StatsWriter() {
    close();
}

void StatsWriter::add(const FrameStats& row) {
    if (json_) {
        rows_.push_back(row);
        return;
    }
    write_csv_row(file_, row);
    std::fflush(file_);
}

void StatsWriter::close() {
    if (!file_) return;
    if (json_) {
        std::fputs("[\n", file_);
        for (size_t i = 0; i < rows_.size(); ++i)
            write_json_row(file_, rows_[i], i + 1 == rows_.size());
        std::fputs("]\n", file_);
    }
    std::fclose(file_);
    file_ = nullptr;
}

}  // namespace dr
