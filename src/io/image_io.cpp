#include "io/image_io.h"

#include <OpenImageIO/imageio.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "geom/mesh.h"
#include "io/file_checks.h"

namespace dr {

namespace {

namespace fs = std::filesystem;

bool keeps_float(const std::string& path) {
    const std::string ext = lower_extension(path);
    return ext == ".exr" || ext == ".hdr";
}

uint8_t to_srgb8(float linear) {
    const float c = std::clamp(linear, 0.f, 1.f);
    const float s = c <= 0.0031308f ? 12.92f * c : 1.055f * std::pow(c, 1.f / 2.4f) - 0.055f;
    return uint8_t(std::lround(s * 255.f));
}

// The temporary file of `target` written by process `pid`: hidden, and with the extension kept
// last, because OpenImageIO chooses the format from it.
std::string temp_prefix(const fs::path& target) {
    return "." + target.stem().string() + ".partial-";
}

fs::path temp_beside(const fs::path& target) {
    return target.parent_path() /
           (temp_prefix(target) + std::to_string(::getpid()) + target.extension().string());
}

bool is_pid(const std::string& text) {
    return !text.empty() && text.find_first_not_of("0123456789") == std::string::npos;
}

void write_file(const Image& img, const std::string& file, const std::string& shown) {
    auto out = OIIO::ImageOutput::create(file);
    if (!out) throw InputError(shown + ": OpenImageIO cannot write this format");
    const bool as_float = keeps_float(file);
    OIIO::ImageSpec spec(img.width, img.height, 3,
                         as_float ? OIIO::TypeDesc::FLOAT : OIIO::TypeDesc::UINT8);
    if (!as_float) spec.attribute("oiio:ColorSpace", "sRGB");
    if (!out->open(file, spec)) throw InputError(shown + ": cannot write: " + out->geterror());
    bool ok;
    if (as_float) {
        ok = out->write_image(OIIO::TypeDesc::FLOAT, img.rgb.data());
    } else {
        std::vector<uint8_t> bytes(img.rgb.size());
        std::transform(img.rgb.begin(), img.rgb.end(), bytes.begin(), to_srgb8);
        ok = out->write_image(OIIO::TypeDesc::UINT8, bytes.data());
    }
    const bool closed = out->close();
    if (!ok || !closed) throw InputError(shown + ": write failed: " + out->geterror());
}

}  // namespace

void check_image_format(const std::string& path) {
    auto out = OIIO::ImageOutput::create(path);
    if (!out)
        throw InputError(path + ": OpenImageIO cannot write '" + lower_extension(path) +
                         "' files (use .png, .exr, .bmp, .jpg or .tif)");
}

void write_image(const Image& img, const std::string& path) {
    const fs::path target(path);
    const fs::path temp = temp_beside(target);
    try {
        write_file(img, temp.string(), path);
        std::error_code ec;
        fs::rename(temp, target, ec);
        if (ec)
            throw InputError(path + ": cannot move the finished frame into place: " + ec.message());
        for (const std::string& stale : partial_files(path)) fs::remove(stale, ec);
    } catch (...) {
        std::error_code ignore;
        fs::remove(temp, ignore);
        throw;
    }
}

std::vector<std::string> partial_files(const std::string& path) {
    const fs::path target(path);
    const fs::path dir = target.parent_path().empty() ? fs::path(".") : target.parent_path();
    const std::string prefix = temp_prefix(target), ext = target.extension().string();
    std::vector<std::string> found;
    std::error_code ec;
    for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
        const std::string name = it->path().filename().string();
        if (name.size() <= prefix.size() + ext.size() || name.compare(0, prefix.size(), prefix) ||
            name.compare(name.size() - ext.size(), ext.size(), ext))
            continue;
        if (is_pid(name.substr(prefix.size(), name.size() - prefix.size() - ext.size())))
            found.push_back((target.parent_path() / name).string());
    }
    return found;
}

bool image_complete(const std::string& path, int width, int height) {
    auto in = OIIO::ImageInput::open(path);
    if (!in) return false;
    const OIIO::ImageSpec& spec = in->spec();
    if (spec.width != width || spec.height != height) return false;
    // A header alone proves nothing (a copy cut short keeps it): decode every pixel.
    std::vector<float> pixels(size_t(spec.width) * spec.height * spec.nchannels);
    const bool ok = in->read_image(0, 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, pixels.data());
    in->close();
    return ok;
}

}  // namespace dr
