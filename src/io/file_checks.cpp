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

std::string printable(const std::string& text) {
    std::string out;
    for (const unsigned char c : text) {
        if (c >= 0x20 && c < 0x7f) {
            out += char(c);
            continue;
        }
        static const char kHex[] = "0123456789abcdef";
        out += {'\\', 'x', kHex[c >> 4], kHex[c & 15]};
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
