#include "io/stats.h"

#include <filesystem>
#include <functional>

#include "geom/mesh.h"

namespace dr {

namespace {

// The columns, once: CSV and JSON are both written from this list.
struct Column {
    const char* name;
    std::function<std::string(const FrameStats&)> value;
};

std::string fixed(double v, int digits) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", digits, v);
    return buf;
}

std::string general(double v) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.9g", v);
    return buf;
}

const std::vector<Column>& columns() {
    static const std::vector<Column> cols = {
        {"frame", [](const FrameStats& r) { return std::to_string(r.frame); }},
        {"action", [](const FrameStats& r) { return r.action; }},
        {"rebuilds", [](const FrameStats& r) { return std::to_string(r.rebuilds); }},
        {"refits", [](const FrameStats& r) { return std::to_string(r.refits); }},
        {"topology_changes",
         [](const FrameStats& r) { return std::to_string(r.topology_changes); }},
        {"rotations", [](const FrameStats& r) { return std::to_string(r.rotations); }},
        {"subtrees_rebuilt",
         [](const FrameStats& r) { return std::to_string(r.subtrees_rebuilt); }},
        {"subtree_prims", [](const FrameStats& r) { return std::to_string(r.subtree_prims); }},
        {"deform_ms", [](const FrameStats& r) { return fixed(r.deform_ms, 4); }},
        {"build_ms", [](const FrameStats& r) { return fixed(r.build_ms, 4); }},
        {"refit_ms", [](const FrameStats& r) { return fixed(r.refit_ms, 4); }},
        {"render_ms", [](const FrameStats& r) { return fixed(r.render_ms, 4); }},
        {"rays", [](const FrameStats& r) { return std::to_string(r.rays); }},
        {"rays_per_s", [](const FrameStats& r) { return fixed(r.rays_per_s, 1); }},
        {"box_tests_per_ray", [](const FrameStats& r) { return fixed(r.box_tests_per_ray, 3); }},
        {"tri_tests_per_ray", [](const FrameStats& r) { return fixed(r.tri_tests_per_ray, 3); }},
        {"sah_cost", [](const FrameStats& r) { return general(r.sah_cost); }},
        {"volume", [](const FrameStats& r) { return general(r.volume); }},
        {"sah_ratio", [](const FrameStats& r) { return fixed(r.sah_ratio, 6); }},
        {"volume_ratio", [](const FrameStats& r) { return fixed(r.volume_ratio, 6); }},
    };
    return cols;
}

std::string csv_header() {
    std::string line;
    for (const Column& c : columns()) line += (line.empty() ? "" : ",") + std::string(c.name);
    return line + "\n";
}

std::string csv_row(const FrameStats& r) {
    std::string line;
    for (const Column& c : columns()) line += (line.empty() ? "" : ",") + c.value(r);
    return line + "\n";
}

std::string json_row(const FrameStats& r) {
    std::string obj;
    for (const Column& c : columns()) {
        const bool text = std::string(c.name) == "action";
        obj += (obj.empty() ? "{" : ", ") + std::string("\"") + c.name +
               "\": " + (text ? "\"" + c.value(r) + "\"" : c.value(r));
    }
    return obj + "}";
}

}  // namespace

std::string json_quote(const std::string& text) {
    std::string out = "\"";
    for (const char ch : text) {
        const unsigned char c = static_cast<unsigned char>(ch);
        if (c == '"' || c == '\\') {
            out += '\\';
            out += ch;
        } else if (c < 0x20) {
            char buf[8];
            std::snprintf(buf, sizeof buf, "\\u%04x", c);
            out += buf;
        } else {
            out += ch;
        }
    }
    return out + "\"";
}

StatsWriter::StatsWriter(const std::string& path) : path_(path) {
    const std::string ext = std::filesystem::path(path).extension().string();
    if (ext != ".csv" && ext != ".json")
        throw InputError("--stats " + path + ": expected a .csv or .json file name");
    json_ = ext == ".json";
    file_ = std::fopen(path.c_str(), "w");
    if (!file_) throw InputError("--stats " + path + ": cannot be opened for writing");
    if (!json_) {
        std::fputs(csv_header().c_str(), file_);
        std::fflush(file_);
    }
}

StatsWriter::~StatsWriter() {
    // When a run ends on an error, the rows so far are still written; the error that ended the
    // run is the one reported, and a destructor must not throw.
    try {
        close();
    } catch (const OutputError&) {
    }
}

void StatsWriter::add(const FrameStats& row) {
    if (json_) {
        rows_.push_back(row);
        return;
    }
    std::fputs(csv_row(row).c_str(), file_);
    // Flushed per row, so an interrupted run keeps every finished frame's row.
    if (std::fflush(file_) != 0) fail_write();
}

void StatsWriter::fail_write() {
    std::fclose(file_);
    file_ = nullptr;
    throw OutputError("--stats " + path_ + ": write failed (disk full?)");
}

void StatsWriter::close() {
    if (!file_) return;
    if (json_) {
        std::fputs("[\n", file_);
        for (size_t i = 0; i < rows_.size(); ++i)
            std::fprintf(file_, "  %s%s\n", json_row(rows_[i]).c_str(),
                         i + 1 == rows_.size() ? "" : ",");
        std::fputs("]\n", file_);
    }
    if (std::ferror(file_) || std::fflush(file_) != 0) fail_write();
    const bool closed = std::fclose(file_) == 0;
    file_ = nullptr;
    if (!closed) throw OutputError("--stats " + path_ + ": write failed (disk full?)");
}

}  // namespace dr
