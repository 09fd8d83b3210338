#include "io/frame_pattern.h"

#include <cstdio>

#include "geom/mesh.h"

namespace dr {

FramePattern::FramePattern(const std::string& pattern) : spelling_(pattern) {
    const size_t hash = pattern.find('#');
    const size_t pct = pattern.find('%');
    if (hash != std::string::npos && (pct == std::string::npos || hash < pct)) {
        size_t end = hash;
        while (end < pattern.size() && pattern[end] == '#') ++end;
        prefix_ = pattern.substr(0, hash);
        suffix_ = pattern.substr(end);
        width_ = int(end - hash);
        return;
    }
    if (pct == std::string::npos) {
        prefix_ = pattern;
        return;
    }
    size_t i = pct + 1;
    int width = 0;
    while (i < pattern.size() && pattern[i] >= '0' && pattern[i] <= '9' && width < 100)
        width = width * 10 + (pattern[i++] - '0');
    if (i >= pattern.size() || pattern[i] != 'd')
        throw InputError("output pattern '" + pattern +
                         "': the frame field must be a run of '#' or %d / %04d");
    prefix_ = pattern.substr(0, pct);
    suffix_ = pattern.substr(i + 1);
    width_ = width;
}

std::string FramePattern::path(int frame) const {
    if (!has_frame_field()) return prefix_;
    char digits[128];
    std::snprintf(digits, sizeof digits, "%0*d", width_, frame);
    return prefix_ + digits + suffix_;
}

std::string FramePattern::printf_spelling() const {
    auto escaped = [](const std::string& text) {
        std::string out;
        for (char c : text) out += c == '%' ? std::string("%%") : std::string(1, c);
        return out;
    };
    const std::string field = width_ > 0 ? "%0" + std::to_string(width_) + "d" : "%d";
    return escaped(prefix_) + field + escaped(suffix_);
}

}  // namespace dr
