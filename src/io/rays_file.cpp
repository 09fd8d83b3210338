#include "io/rays_file.h"

#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>

#include "geom/mesh.h"
#include "io/file_checks.h"

namespace dr {

namespace {

// Splits on blanks and parses each field with from_chars: exact, locale-free, and strict about
// trailing junk such as "1.0x".
std::vector<float> parse_numbers(const std::string& line, const std::string& where) {
    std::vector<float> out;
    size_t i = 0;
    while (i < line.size()) {
        while (i < line.size() && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r')) ++i;
        if (i >= line.size()) break;
        size_t j = i;
        while (j < line.size() && line[j] != ' ' && line[j] != '\t' && line[j] != '\r') ++j;
        const char* b = line.data() + i;
        const char* e = line.data() + j;
        if (*b == '+') ++b;  // from_chars rejects a leading '+', people write it
        float v;
        auto [ptr, ec] = std::from_chars(b, e, v);
        if (ec != std::errc() || ptr != e)
            throw InputError(where + ": '" + line.substr(i, j - i) + "' is not a number");
        out.push_back(v);
        i = j;
    }
    return out;
}

}  // namespace

std::vector<Ray> load_rays(const std::string& path) {
    check_readable_file(path, "rays file");
    std::ifstream in(path);
    std::vector<Ray> rays;
    std::string line;
    for (size_t number = 1; std::getline(in, line); ++number) {
        const std::string where = path + ":" + std::to_string(number);
        const size_t hash = line.find('#');
        if (hash != std::string::npos) line.resize(hash);
        const std::vector<float> v = parse_numbers(line, where);
        if (v.empty()) continue;
        if (v.size() != 6 && v.size() != 7)
            throw InputError(where + ": expected 'ox oy oz dx dy dz [tmax]', got " +
                             std::to_string(v.size()) + " numbers");
        Ray r;
        r.origin = {v[0], v[1], v[2]};
        r.dir = {v[3], v[4], v[5]};
        if (v.size() == 7) r.tmax = v[6];
        for (int k = 0; k < 6; ++k)
            if (!std::isfinite(v[k]))
                throw InputError(where + ": origin and direction must be finite");
        if (r.dir == glm::vec3(0)) throw InputError(where + ": the direction is zero");
        if (std::isnan(r.tmax) || r.tmax <= 0.f)
            throw InputError(where + ": tmax must be greater than 0");
        rays.push_back(r);
    }
    if (in.bad()) throw InputError(path + ": read error");
    return rays;
}

}  // namespace dr
