#include "app/cli_flags.h"

#include <cmath>
#include <cstdio>

#include "base/chunks.h"
#include "geom/mesh.h"

namespace dr::app {

namespace {

// `part` as a whole decimal number, or an InputError saying `usage`.
int parse_int(const std::string& part, const std::string& usage) {
    size_t used = 0;
    int v = 0;
    try {
        v = std::stoi(part, &used);
    } catch (const std::exception&) {
        used = std::string::npos;
    }
    if (part.empty() || used != part.size()) throw InputError(usage);
    return v;
}

}  // namespace

FrameRange parse_frames(const std::string& text, const SequenceSettings& s) {
    if (text.empty()) return {s.first_frame, s.last_frame()};
    const size_t colon = text.find(':');
    const std::string usage = "--frames " + text + ": expected A:B (inclusive) or a single frame";
    FrameRange r;
    r.first = parse_int(text.substr(0, colon), usage);
    r.last = colon == std::string::npos ? r.first : parse_int(text.substr(colon + 1), usage);
    if (r.first > r.last) throw InputError("--frames " + text + ": the range is empty (A > B)");
    if (r.first < s.first_frame || r.last > s.last_frame())
        throw InputError("--frames " + text + ": outside the sequence's frames " +
                         std::to_string(s.first_frame) + ":" + std::to_string(s.last_frame()));
    return r;
}

FrameRange parse_chunk(const std::string& text, FrameRange range) {
    const std::string usage =
        "--chunk " + text + ": expected K/N, chunk K of N counting from 0 (0 <= K < N), e.g. 0/4";
    const size_t slash = text.find('/');
    if (slash == std::string::npos || text.find_first_not_of("0123456789/") != std::string::npos)
        throw InputError(usage);
    const int k = parse_int(text.substr(0, slash), usage);
    const int n = parse_int(text.substr(slash + 1), usage);
    if (n < 1 || k >= n) throw InputError(usage);
    check_chunk_count("--chunk " + text, n, range);
    return chunk_range(range, k, n);
}

void check_chunk_count(const std::string& flag, int n, FrameRange range) {
    if (n > range.count())
        throw InputError(flag + ": " + std::to_string(n) + " chunks but only " +
                         std::to_string(range.count()) + " frames to split");
}

FrameRange chunk_range(FrameRange range, int k, int n) {
    const ChunkBounds b = chunk_bounds(range.count(), k, n);
    return {range.first + b.begin, range.first + b.end - 1};
}

std::string list_ranges(const std::vector<int>& sorted, char sep) {
    std::string out;
    for (size_t i = 0; i < sorted.size();) {
        size_t j = i;
        while (j + 1 < sorted.size() && sorted[j + 1] == sorted[j] + 1) ++j;
        if (!out.empty()) out += ',';
        out += std::to_string(sorted[i]);
        if (j > i) out += sep + std::to_string(sorted[j]);
        i = j + 1;
    }
    return out;
}

void SettingsFlags::apply(SequenceSettings& s) const {
    if (!pattern.empty()) s.pattern = pattern;
    if (!policy.empty()) s.policy = policy;
    if (samples > 0) s.samples = samples;
    apply_resolution(resolution, s);
}

void SettingsFlags::apply_shutter(Sequence& seq) const {
    Shutter& sh = seq.scene.shutter;
    if (motion_steps > 0) sh.steps = motion_steps;
    if (!shutter.empty()) {
        double open = 0, close = 0;
        char comma = 0, extra = 0;
        if (std::sscanf(shutter.c_str(), "%lf%c%lf%c", &open, &comma, &close, &extra) != 3 ||
            comma != ',' || !std::isfinite(open) || !std::isfinite(close) ||
            std::abs(open) > kMaxShutterFrames || std::abs(close) > kMaxShutterFrames)
            throw InputError("--shutter " + shutter +
                             ": expected OPEN,CLOSE in frames from -1 to 1, e.g. -0.25,0.25");
        if (close < open)
            throw InputError("--shutter " + shutter + ": close must not come before open");
        sh.open = float(open);
        sh.close = float(close);
    }
    check_shutter(seq, "--shutter");
}

void apply_resolution(const std::string& text, SequenceSettings& s) {
    if (text.empty()) return;
    int w = 0, h = 0;
    char x = 0, extra = 0;
    if (std::sscanf(text.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || (x != 'x' && x != 'X') ||
        w < 1 || h < 1 || w > 32768 || h > 32768)
        throw InputError("--resolution " + text + ": expected WxH, e.g. 800x600");
    s.width = w;
    s.height = h;
}

void TreeFlags::add_to(CLI::App& cmd) {
    cmd.add_option("--builder", builder, "tree builder: midpoint, sah or lbvh")
        ->capture_default_str();
    cmd.add_option("--leaf-size", options.leaf_size, "most triangles per leaf (1-255)")
        ->capture_default_str();
    cmd.add_option("--bins", options.sah_bins,
                   "SAH bins per axis (2-256; 10 = the seed's 9 planes)")
        ->capture_default_str();
}

BuildOptions TreeFlags::resolve() const {
    BuildOptions o = options;
    try {
        o.strategy = parse_split_strategy(builder);
        check_build_options(o);
    } catch (const InputError& e) {
        throw InputError(std::string("--builder/--leaf-size/--bins: ") + e.what());
    }
    return o;
}

}  // namespace dr::app
