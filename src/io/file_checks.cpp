#include "io/file_checks.h"

#include <algorithm>
#include <filesystem>
#include <fstream>

#include "geom/mesh.h"

namespace dr {

std::string lower_extension(const std::string& path) {
    std::string ext = std::filesystem::path(path).extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(),
                   [](unsigned char c) { return char(std::tolower(c)); });
    return ext;
}

void check_readable_file(const std::string& path, const std::string& kind) {
    namespace fs = std::filesystem;
    std::error_code ec;
    const fs::file_status st = fs::status(path, ec);
    if (!fs::exists(st)) throw InputError(path + ": no such file");
    if (fs::is_directory(st)) throw InputError(path + ": is a directory, not a " + kind);
    // A device or a pipe (/dev/zero, a FIFO) could be read forever: only regular files.
    if (!fs::is_regular_file(st)) throw InputError(path + ": is not a regular file");
    std::ifstream probe(path, std::ios::binary);
    if (!probe) throw InputError(path + ": cannot be opened for reading");
    if (probe.peek() == std::ifstream::traits_type::eof()) throw InputError(path + ": is empty");
}

}  // namespace dr
