#include "io/mesh_text.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <regex>
#include <sstream>
#include <vector>

#include "geom/mesh.h"
#include "io/file_checks.h"

namespace dr {

namespace {

std::string without_comment(std::string line) {
    const size_t hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    return line;
}

bool parse_float(const std::string& t, float& v) {
    const char* b = t.data() + (t.size() > 1 && t[0] == '+' ? 1 : 0);
    const char* e = t.data() + t.size();
    auto [ptr, ec] = std::from_chars(b, e, v);
    return ec == std::errc() && ptr == e && std::isfinite(v);
}

bool parse_long(const std::string& t, long& v) {
    auto [ptr, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
    return ec == std::errc() && ptr == t.data() + t.size();
}

struct Line {
    size_t number;
    std::vector<std::string> tokens;
};

// The file's non-blank lines without comments, with their 1-based line numbers.
std::vector<Line> content_lines(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    std::vector<Line> lines;
    std::string text;
    for (size_t n = 1; std::getline(in, text); ++n) {
        std::vector<std::string> t = words_of(without_comment(text));
        if (!t.empty()) lines.push_back({n, std::move(t)});
    }
    return lines;
}

[[noreturn]] void fail(const std::string& path, size_t line, const std::string& what) {
    throw InputError(path + ":" + std::to_string(line) + ": " + printable(what));
}

void check_vertex(const std::string& path, const Line& l, size_t first) {
    if (l.tokens.size() < first + 3) fail(path, l.number, "a vertex needs three coordinates");
    for (size_t k = first; k < first + 3; ++k) {
        float v;
        if (!parse_float(l.tokens[k], v))
            fail(path, l.number, "'" + l.tokens[k] + "' is not a finite number");
    }
}

// A face line: its corner count k >= 1 and k vertex indices in 0..nv-1, put in `corners`.
void check_off_face(const std::string& path, const Line& l, long nv, std::vector<long>& corners) {
    corners.clear();
    long k = 0;
    if (!parse_long(l.tokens[0], k) || k < 1 || size_t(k) + 1 > l.tokens.size())
        fail(path, l.number, "expected a face: a corner count and that many vertex indices");
    for (long c = 1; c <= k; ++c) {
        long idx = -1;
        if (!parse_long(l.tokens[size_t(c)], idx) || idx < 0 || idx >= nv)
            fail(path, l.number,
                 "vertex index '" + l.tokens[size_t(c)] + "' is not in 0.." +
                     std::to_string(nv - 1) + " (the file's vertices)");
        corners.push_back(idx);
    }
}

void check_line_count(const std::string& path, const std::vector<Line>& lines, size_t first_vertex,
                      long nv, long nf) {
    const size_t left = lines.size() - std::min(lines.size(), first_vertex);
    if (size_t(nv) > left || size_t(nf) > left - size_t(nv))
        fail(path, lines.back().number,
             "the file ends early: the header promises " + std::to_string(nv) + " vertices and " +
                 std::to_string(nf) + " faces");
}

// The header: OFF, or a flavour whose vertex lines start with the position and carry extras
// after it ([ST][C][N]OFF: texture coordinates, a colour, a normal), which are dropped.
void check_off_header(const std::string& path, const Line& header) {
    static const std::regex kFlavour("(ST)?C?N?OFF");
    static const std::regex kOtherDimension("(ST)?C?N?4?n?OFF");
    const std::string& magic = header.tokens[0];
    if (std::regex_match(magic, kOtherDimension) && !std::regex_match(magic, kFlavour))
        fail(path, header.number,
             "'" + magic + "' files (homogeneous or n-dimensional vertices) are not supported");
    if (!std::regex_match(magic, kFlavour))
        fail(path, header.number, "not an OFF file: the header is '" + magic + "'");
    for (const std::string& t : header.tokens)
        if (t == "BINARY") fail(path, header.number, "binary OFF files are not supported");
}

}  // namespace

std::string checked_off_text(const std::string& path) {
    std::vector<Line> lines = content_lines(path);
    if (lines.empty()) fail(path, 1, "the file is empty: expected an OFF header");
    check_off_header(path, lines[0]);
    // The counts may follow the header on the same line.
    std::vector<std::string> counts(lines[0].tokens.begin() + 1, lines[0].tokens.end());
    size_t next = 1;
    if (counts.empty()) {
        if (lines.size() < 2) fail(path, lines[0].number, "the vertex and face counts are missing");
        counts = lines[1].tokens;
        next = 2;
    }
    const size_t counts_line = lines[next - 1].number;
    long nv = -1, nf = -1;
    if (counts.size() < 2 || !parse_long(counts[0], nv) || !parse_long(counts[1], nf) || nv < 0 ||
        nf < 0)
        fail(path, counts_line, "expected the vertex, face and edge counts");
    check_line_count(path, lines, next, nv, nf);
    std::ostringstream clean;
    clean << "OFF\n" << nv << " " << nf << " 0\n";
    for (long v = 0; v < nv; ++v) {
        const Line& l = lines[next++];
        check_vertex(path, l, 0);
        clean << l.tokens[0] << " " << l.tokens[1] << " " << l.tokens[2] << "\n";
    }
    std::vector<long> corners;
    for (long f = 0; f < nf; ++f) {
        check_off_face(path, lines[next++], nv, corners);
        clean << corners.size();
        for (long idx : corners) clean << " " << idx;
        clean << "\n";
    }
    return clean.str();
}

std::string checked_obj_text(const std::string& path) {
    long vertices = 0;
    std::ostringstream clean;
    for (const Line& l : content_lines(path)) {
        const std::string& kind = l.tokens[0];
        if (kind == "v") {
            check_vertex(path, l, 1);
            clean << "v " << l.tokens[1] << " " << l.tokens[2] << " " << l.tokens[3] << "\n";
            ++vertices;
        } else if (kind == "f") {
            if (l.tokens.size() < 2) fail(path, l.number, "a face needs vertex indices");
            clean << "f";
            for (size_t c = 1; c < l.tokens.size(); ++c) {
                const std::string& corner = l.tokens[c];
                long idx = 0;
                if (!parse_long(corner.substr(0, corner.find('/')), idx) || idx == 0 ||
                    idx > vertices || -idx > vertices)
                    fail(path, l.number,
                         "face corner '" + corner + "' refers to no vertex defined so far");
                clean << " " << (idx > 0 ? idx : vertices + idx + 1);
            }
            clean << "\n";
        }
    }
    return clean.str();
}

}  // namespace dr
