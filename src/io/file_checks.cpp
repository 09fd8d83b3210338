#include "io/file_checks.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "geom/mesh.h"

namespace dr {

std::vector<std::string> words_of(const std::string& line) {
    std::istringstream in(line);
    std::vector<std::string> words;
    for (std::string w; in >> w;) words.push_back(w);
    return words;
}

namespace {

void append_escaped(std::string& out, unsigned char c) {
    static const char kHex[] = "0123456789abcdef";
    out += {'\\', 'x', kHex[c >> 4], kHex[c & 15]};
}

// The length of the UTF-8 sequence of a printable character (U+00A0 and above) at text[i], or 0
// if none starts there: overlong forms, surrogates and C1 controls (U+0080..U+009F) are not one.
size_t utf8_printable_length(const std::string& text, size_t i) {
    const auto at = [&](size_t k) { return k < text.size() ? (unsigned char)text[k] : 0u; };
    const unsigned c = at(i);
    const auto continuation = [&](size_t k, unsigned lo = 0x80, unsigned hi = 0xbf) {
        return at(k) >= lo && at(k) <= hi;
    };
    if (c == 0xc2) return continuation(i + 1, 0xa0) ? 2 : 0;
    if (c >= 0xc3 && c <= 0xdf) return continuation(i + 1) ? 2 : 0;
    if (c >= 0xe0 && c <= 0xef) {
        const unsigned lo = c == 0xe0 ? 0xa0 : 0x80, hi = c == 0xed ? 0x9f : 0xbf;
        return continuation(i + 1, lo, hi) && continuation(i + 2) ? 3 : 0;
    }
    if (c >= 0xf0 && c <= 0xf4) {
        const unsigned lo = c == 0xf0 ? 0x90 : 0x80, hi = c == 0xf4 ? 0x8f : 0xbf;
        return continuation(i + 1, lo, hi) && continuation(i + 2) && continuation(i + 3) ? 4 : 0;
    }
    return 0;
}

}  // namespace

std::string printable(const std::string& text) {
    std::string out;
    for (const unsigned char c : text) {
        if (c >= 0x20 && c < 0x7f)
            out += char(c);
        else
            append_escaped(out, c);
    }
    return out;
}

std::string terminal_safe(const std::string& text) {
    std::string out;
    for (size_t i = 0; i < text.size();) {
        const unsigned char c = (unsigned char)text[i];
        if (c >= 0x20 && c < 0x7f) {
            out += char(c);
            ++i;
        } else if (const size_t n = utf8_printable_length(text, i); n > 0) {
            out.append(text, i, n);
            i += n;
        } else {
            append_escaped(out, c);
            ++i;
        }
    }
    return out;
}

std::string lower_extension(const std::string& path) {
    std::string ext = std::filesystem::path(path).extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(),
                   [](unsigned char c) { return char(std::tolower(c)); });
    return ext;
}

PathLookup look_up(const std::string& path) {
    std::error_code ec;
    PathLookup r{std::filesystem::status(path, ec), {}};
    // A missing file also sets ec; only a lookup that could not decide is a problem.
    if (ec && r.status.type() != std::filesystem::file_type::not_found) r.problem = ec.message();
    return r;
}

namespace {

std::filesystem::file_status decided_status(const std::string& path) {
    const PathLookup l = look_up(path);
    if (!l.problem.empty()) throw InputError(path + ": " + l.problem);
    return l.status;
}

}  // namespace

bool path_exists(const std::string& path) {
    return std::filesystem::exists(decided_status(path));
}

void create_output_dir(const std::filesystem::path& dir) {
    std::error_code ec;
    std::filesystem::create_directories(dir, ec);
    if (ec)
        throw InputError(dir.string() + ": cannot create the output directory: " + ec.message());
}

void check_readable_file(const std::string& path, const std::string& kind) {
    namespace fs = std::filesystem;
    const fs::file_status st = decided_status(path);
    if (!fs::exists(st)) throw InputError(path + ": no such file");
    if (fs::is_directory(st)) throw InputError(path + ": is a directory, not a " + kind);
    // A device or a pipe (/dev/zero, a FIFO) could be read forever: only regular files.
    if (!fs::is_regular_file(st)) throw InputError(path + ": is not a regular file");
    std::ifstream probe(path, std::ios::binary);
    if (!probe) throw InputError(path + ": cannot be opened for reading");
    if (probe.peek() == std::ifstream::traits_type::eof()) throw InputError(path + ": is empty");
}

}  // namespace dr
