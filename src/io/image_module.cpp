// The image module: every use of OpenImageIO. Built as deformray_image_io.so, loaded by
// io/image_io.cpp when the first image is read or written (or linked in with
// DEFORMRAY_LINK_IMAGE_IO). It knows nothing of the rest of deformray, so that it resolves no
// symbol of the binary that loads it.
#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "io/image_module.h"

namespace {

// What a function of the table reports; thrown inside the module only, never across it.
struct Failure {
    int status;
    std::string text;
};

std::string lower_extension(const std::string& path) {
    std::string ext = std::filesystem::path(path).extension().string();
    for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
    return ext;
}

bool keeps_float(const std::string& path) {
    const std::string ext = lower_extension(path);
    return ext == ".exr" || ext == ".hdr";
}

uint8_t to_srgb8(float linear) {
    const float c = std::clamp(linear, 0.f, 1.f);
    const float s = c <= 0.0031308f ? 12.92f * c : 1.055f * std::pow(c, 1.f / 2.4f) - 0.055f;
    return uint8_t(std::lround(s * 255.f));
}

// OpenImageIO's messages may span lines; the user gets one.
std::string one_line(std::string text) {
    std::replace(text.begin(), text.end(), '\n', ' ');
    while (!text.empty() && text.back() == ' ') text.pop_back();
    return text;
}

struct Pixels {
    const float* rgb;
    int width, height;
};

// Encodes `img` with OpenImageIO into `proxy`, or into `file` when proxy is null.
void encode(const Pixels& img, const std::string& file, OIIO::Filesystem::IOProxy* proxy,
            const std::string& shown) {
    auto out = OIIO::ImageOutput::create(file);
    if (!out) throw Failure{DR_IMAGE_INPUT_ERROR, shown + ": OpenImageIO cannot write this format"};
    if (proxy) out->set_ioproxy(proxy);
    const bool as_float = keeps_float(file);
    OIIO::ImageSpec spec(img.width, img.height, 3,
                         as_float ? OIIO::TypeDesc::FLOAT : OIIO::TypeDesc::UINT8);
    if (!as_float) spec.attribute("oiio:ColorSpace", "sRGB");
    if (!out->open(file, spec))
        throw Failure{DR_IMAGE_OUTPUT_ERROR,
                      shown + ": cannot write: " + one_line(out->geterror())};
    const size_t count = size_t(img.width) * size_t(img.height) * 3;
    bool ok;
    if (as_float) {
        ok = out->write_image(OIIO::TypeDesc::FLOAT, img.rgb);
    } else {
        std::vector<uint8_t> bytes(count);
        std::transform(img.rgb, img.rgb + count, bytes.begin(), to_srgb8);
        ok = out->write_image(OIIO::TypeDesc::UINT8, bytes.data());
    }
    const bool closed = out->close();
    if (!ok || !closed)
        throw Failure{DR_IMAGE_OUTPUT_ERROR,
                      shown + ": write failed: " + one_line(out->geterror())};
}

// Writes `bytes` to a new `file`, seeing every error (ENOSPC, EFBIG, EIO) of write and close
// before the file could be renamed into place. (No fsync: an interrupted or failed run is what
// this guards against, not a power cut, and a sync per frame would cost more than small frames.)
void write_bytes(const std::vector<unsigned char>& bytes, const std::string& file,
                 const std::string& shown) {
    const int fd = ::open(file.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0)
        throw Failure{DR_IMAGE_OUTPUT_ERROR, shown + ": cannot write: " + std::strerror(errno)};
    size_t done = 0;
    int error = 0;
    while (done < bytes.size() && error == 0) {
        const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
        if (n > 0)
            done += size_t(n);
        else if (n == 0)
            error = ENOSPC;
        else if (errno != EINTR)
            error = errno;
    }
    if (::close(fd) != 0 && error == 0) error = errno;
    if (error)
        throw Failure{DR_IMAGE_OUTPUT_ERROR, shown + ": write failed: " + std::strerror(error)};
}

// OpenImageIO's own file writers report success when the disk fills up (measured: under a 1 kB
// file size limit its PNG and EXR writers leave a 1 kB file and return true), so the image is
// encoded in memory and written with checked system calls; a format whose writer cannot encode
// to memory is written by OpenImageIO and reported unchecked, for the caller to read back whole.
int write_complete_file(const Pixels& img, const std::string& file, const std::string& shown) {
    const auto writer = OIIO::ImageOutput::create(file);
    if (writer && writer->supports("ioproxy")) {
        OIIO::Filesystem::IOVecOutput memory;
        encode(img, file, &memory, shown);
        write_bytes(memory.buffer(), file, shown);
        return DR_IMAGE_OK;
    }
    encode(img, file, nullptr, shown);
    return DR_IMAGE_UNCHECKED;
}

void put(DrImageMessage* message, const std::string& text) {
    const size_t n = std::min(text.size(), sizeof(message->text) - 1);
    std::memcpy(message->text, text.data(), n);
    message->text[n] = '\0';
}

int can_write(const char* path) {
    try {
        return OIIO::ImageOutput::create(path) ? 1 : 0;
    } catch (...) {
        return -1;
    }
}

int write_file(const float* rgb, int width, int height, const char* file, const char* shown,
               DrImageMessage* message) {
    try {
        return write_complete_file(Pixels{rgb, width, height}, file, shown);
    } catch (const Failure& f) {
        put(message, f.text);
        return f.status;
    } catch (const std::exception& e) {
        put(message, std::string(shown) + ": " + e.what());
        return DR_IMAGE_INTERNAL_ERROR;
    } catch (...) {
        put(message, std::string(shown) + ": unknown failure in the image module");
        return DR_IMAGE_INTERNAL_ERROR;
    }
}

// A frame that does not decode is an answer here, not an error, so OpenImageIO's error messages
// are taken and dropped. They must be taken: OpenImageIO keeps each one in a thread-local table
// until retrieved, even after the ImageInput is gone, so a `verify` of many bad frames would
// otherwise pile them up.
bool decodes(const char* path, int width, int height) {
    auto in = OIIO::ImageInput::open(path);
    if (!in) {
        (void)OIIO::geterror();
        return false;
    }
    const OIIO::ImageSpec& spec = in->spec();
    bool ok = spec.width == width && spec.height == height;
    if (ok) {
        // A header alone proves nothing (a copy cut short keeps it): decode every pixel.
        std::vector<float> pixels(size_t(spec.width) * spec.height * spec.nchannels);
        ok = in->read_image(0, 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, pixels.data());
    }
    in->close();
    (void)in->geterror();
    return ok;
}

int decodes_whole(const char* path, int width, int height) {
    try {
        return decodes(path, width, height) ? 1 : 0;
    } catch (...) {
        return -1;
    }
}

int read_size(const char* path, int* width, int* height, DrImageMessage* message) {
    try {
        auto in = OIIO::ImageInput::open(path);
        if (!in) {
            const std::string why = OIIO::geterror();
            put(message, why.substr(0, why.find('\n')));
            return DR_IMAGE_INPUT_ERROR;
        }
        *width = in->spec().width;
        *height = in->spec().height;
        in->close();
        (void)in->geterror();
        return DR_IMAGE_OK;
    } catch (const std::exception& e) {
        put(message, e.what());
        return DR_IMAGE_INTERNAL_ERROR;
    }
}

const DrImageModule kTable = {DR_IMAGE_MODULE_ABI, sizeof(DrImageModule), can_write,
                              write_file,          decodes_whole,         read_size};

}  // namespace

extern "C" __attribute__((visibility("default"))) const DrImageModule* deformray_image_module(
    void) {
    return &kTable;
}
