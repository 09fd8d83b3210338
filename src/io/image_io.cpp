#include "io/image_io.h"

#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>

#include "geom/mesh.h"
#include "io/file_checks.h"
#include "io/image_module_load.h"

namespace dr {

namespace {

namespace fs = std::filesystem;

uint32_t big_endian_u32(const unsigned char* b) {
    return uint32_t(b[0]) << 24 | uint32_t(b[1]) << 16 | uint32_t(b[2]) << 8 | uint32_t(b[3]);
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

// The frame in `temp`, complete: the module encodes it (in memory where the format allows, then
// with checked system calls), and a frame its writer could not check is read back whole.
void write_complete_file(const Image& img, const std::string& temp, const std::string& shown) {
    DrImageMessage message{};
    const int status = image_module().write_file(img.rgb.data(), img.width, img.height,
                                                 temp.c_str(), shown.c_str(), &message);
    switch (status) {
        case DR_IMAGE_OK:
            return;
        case DR_IMAGE_UNCHECKED:
            if (!image_complete(temp, img.width, img.height))
                throw OutputError(shown +
                                  ": the written frame does not read back whole (disk full?)");
            return;
        case DR_IMAGE_INPUT_ERROR:
            throw InputError(message.text);
        case DR_IMAGE_OUTPUT_ERROR:
            throw OutputError(message.text);
        default:
            throw std::runtime_error(message.text);
    }
}

// What a PNG's IHDR declares, where libpng would refuse it (png_handle_IHDR), false.
struct PngHeader {
    uint32_t width = 0, height = 0;
    int bits_per_pixel = 0;
    bool interlaced = false, needs_palette = false;
};
bool read_png_header(const unsigned char* data, uint32_t length, PngHeader& h) {
    if (length != 13) return false;
    h.width = big_endian_u32(data);
    h.height = big_endian_u32(data + 4);
    const int depth = data[8], colour = data[9];
    // libpng's default limits (PNG_USER_WIDTH_MAX and PNG_USER_HEIGHT_MAX).
    constexpr uint32_t kLargest = 1000000;
    if (h.width == 0 || h.height == 0 || h.width > kLargest || h.height > kLargest) return false;
    int channels = 0;  // the PNG specification's table of allowed depths per colour type
    const bool depth_8_16 = depth == 8 || depth == 16;
    if (colour == 0 && (depth == 1 || depth == 2 || depth == 4 || depth_8_16)) channels = 1;
    if (colour == 2 && depth_8_16) channels = 3;
    if (colour == 3 && (depth == 1 || depth == 2 || depth == 4 || depth == 8)) channels = 1;
    if (colour == 4 && depth_8_16) channels = 2;
    if (colour == 6 && depth_8_16) channels = 4;
    if (channels == 0 || data[10] != 0 || data[11] != 0 || data[12] > 1) return false;
    h.bits_per_pixel = channels * depth;
    h.interlaced = data[12] == 1;
    h.needs_palette = colour == 3;
    return true;
}

// Inflates a PNG's IDAT stream as it comes and checks what libpng would stop at: zlib data that
// does not decode or fails its Adler-32, a row whose filter type is not 0-4, and more or less
// data than the header's rows (per Adam7 pass when interlaced) hold.
class PngPixelCheck {
  public:
    explicit PngPixelCheck(const PngHeader& h) : header_(h) {
        if (inflateInit(&z_) != Z_OK) failed_ = true;
        enter_pass(0);
    }
    ~PngPixelCheck() { inflateEnd(&z_); }
    PngPixelCheck(const PngPixelCheck&) = delete;
    PngPixelCheck& operator=(const PngPixelCheck&) = delete;

    // The data of the next IDAT chunk. Inflates until the chunk is used up and nothing is left
    // pending (the output buffer was not filled), or the stream ends.
    void feed(unsigned char* data, uint32_t length) {
        z_.next_in = data;
        z_.avail_in = length;
        if (ended_ && length > 0) failed_ = true;  // data after the end of the stream
        for (bool pending = true; !failed_ && !ended_ && (z_.avail_in > 0 || pending);) {
            unsigned char out[1 << 16];
            z_.next_out = out;
            z_.avail_out = sizeof(out);
            const int rc = inflate(&z_, Z_NO_FLUSH);
            if (rc == Z_BUF_ERROR && z_.avail_in == 0) break;  // waits for the next chunk
            if (rc != Z_OK && rc != Z_STREAM_END) failed_ = true;
            ended_ = rc == Z_STREAM_END;
            if (ended_ && z_.avail_in > 0) failed_ = true;
            pending = z_.avail_out == 0;
            take(out, sizeof(out) - z_.avail_out);
        }
    }
    // At IEND: whether the stream ended with every row and nothing more.
    bool whole() const { return !failed_ && ended_ && pass_ == passes(); }

  private:
    struct Pass {
        uint32_t x0, y0, dx, dy;
    };
    int passes() const { return header_.interlaced ? 7 : 1; }
    // Enters the first pass from p on that has pixels; pass_ == passes() once none is left.
    void enter_pass(int p) {
        static constexpr Pass kAdam7[7] = {{0, 0, 8, 8}, {4, 0, 8, 8}, {0, 4, 4, 8}, {2, 0, 4, 4},
                                           {0, 2, 2, 4}, {1, 0, 2, 2}, {0, 1, 1, 2}};
        static constexpr Pass kWhole = {0, 0, 1, 1};
        for (pass_ = p; pass_ < passes(); ++pass_) {
            const Pass& q = header_.interlaced ? kAdam7[pass_] : kWhole;
            const uint64_t w = header_.width > q.x0 ? (header_.width - q.x0 + q.dx - 1) / q.dx : 0;
            rows_left_ = header_.height > q.y0 ? (header_.height - q.y0 + q.dy - 1) / q.dy : 0;
            row_bytes_ = 1 + (w * uint64_t(header_.bits_per_pixel) + 7) / 8;
            if (w > 0 && rows_left_ > 0) return;
        }
    }
    void take(const unsigned char* out, size_t n) {
        for (size_t at = 0; at < n && !failed_;) {
            if (left_in_row_ == 0) {
                if (pass_ == passes() || out[at] > 4) {  // past the last row, or a filter type
                    failed_ = true;
                    return;
                }
                left_in_row_ = row_bytes_;
            }
            const uint64_t step = std::min<uint64_t>(left_in_row_, n - at);
            left_in_row_ -= step;
            at += size_t(step);
            if (left_in_row_ == 0 && --rows_left_ == 0) enter_pass(pass_ + 1);
        }
    }

    PngHeader header_;
    z_stream z_{};
    bool failed_ = false, ended_ = false;
    int pass_ = 0;
    uint64_t rows_left_ = 0, row_bytes_ = 0, left_in_row_ = 0;
};

// The next chunk of a PNG file of `size` bytes, from offset `at` (moved past it), into `chunk`
// (type, data, CRC) with its data's length; false when it is cut short or fails its CRC.
bool read_png_chunk(std::ifstream& in, uint64_t size, uint64_t& at,
                    std::vector<unsigned char>& chunk, uint32_t& length) {
    unsigned char length_bytes[4];  // big-endian, as the CRC below
    if (!in.read(reinterpret_cast<char*>(length_bytes), 4)) return false;
    length = big_endian_u32(length_bytes);
    at += 12 + uint64_t(length);
    if (at > size) return false;
    chunk.resize(size_t(length) + 8);
    if (!in.read(reinterpret_cast<char*>(chunk.data()), std::streamsize(chunk.size())))
        return false;
    const uLong crc = crc32(crc32(0L, Z_NULL, 0), chunk.data(), uInt(length + 4));
    return crc == big_endian_u32(chunk.data() + length + 4);
}

// Whether the PNG file at `path` is whole and will decode: the signature, then chunks whose
// declared lengths all fit and whose CRCs match, in the order the specification gives (IHDR
// first, every type four letters, a palette before the pixel data where the colour type needs
// one, the IDAT chunks in one run, no critical chunk but those four), up to IEND, with pixel data
// that inflates to the rows the header declares (PngPixelCheck). A frame cut short (a copy
// interrupted, a full disk) or damaged in place fails this, and so does one of another size
// than width x height, before any inflating (which that size bounds). It is checked before libpng
// sees the file because libpng meets each of these by printing "libpng error: ..." to stderr (a
// second line beside ours) and longjmp-ing out of OpenImageIO's read callback, past the destructor
// of the message string it was building (a leak LeakSanitizer reports).
bool png_chunks_complete(const std::string& path, uint32_t width, uint32_t height) {
    std::error_code ec;
    const uint64_t size = fs::file_size(path, ec);
    std::ifstream in(path, std::ios::binary);
    unsigned char head[8];
    static const unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    if (ec || !in.read(reinterpret_cast<char*>(head), 8) || std::memcmp(head, kSignature, 8) != 0)
        return false;
    std::vector<unsigned char> chunk;  // type, data, CRC
    PngHeader header;
    std::unique_ptr<PngPixelCheck> pixels;
    bool palette = false, after_pixels = false;
    for (uint64_t at = 8;;) {
        const bool first = at == 8;
        uint32_t length;
        if (!read_png_chunk(in, size, at, chunk, length)) return false;
        const std::string type(chunk.begin(), chunk.begin() + 4);
        if (!std::all_of(type.begin(), type.end(),
                         [](char c) { return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z'); }))
            return false;  // a chunk type is four ASCII letters
        if (first != (type == "IHDR")) return false;
        if (first) {
            if (!read_png_header(chunk.data() + 4, length, header) || header.width != width ||
                header.height != height)
                return false;
            continue;
        }
        if (type == "IDAT") {
            if (after_pixels || (header.needs_palette && !palette)) return false;
            if (!pixels) pixels = std::make_unique<PngPixelCheck>(header);
            pixels->feed(chunk.data() + 4, length);
            continue;
        }
        if (pixels) after_pixels = true;
        if (type == "IEND") return pixels && pixels->whole();
        if (type == "PLTE") {
            if (pixels || palette || length == 0 || length % 3 != 0 || length > 3 * 256)
                return false;
            palette = true;
        } else if (!(type[0] & 0x20)) {
            return false;  // a critical chunk libpng does not know
        }
    }
}

}  // namespace

void check_image_format(const std::string& path) {
    const int writable = image_module().can_write(path.c_str());
    if (writable < 0) throw std::runtime_error(path + ": the image module failed");
    if (writable == 0)
        throw InputError(path + ": OpenImageIO cannot write '" + lower_extension(path) +
                         "' files (use .png, .exr, .bmp, .jpg or .tif)");
}

void write_image(const Image& img, const std::string& path) {
    const fs::path target(path);
    const fs::path temp = temp_beside(target);
    try {
        write_complete_file(img, temp.string(), path);
        std::error_code ec;
        fs::rename(temp, target, ec);
        if (ec)
            throw OutputError(path +
                              ": cannot move the finished frame into place: " + ec.message());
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
    if (lower_extension(path) == ".png" &&
        !png_chunks_complete(path, uint32_t(width), uint32_t(height)))
        return false;
    const int whole = image_module().decodes_whole(path.c_str(), width, height);
    if (whole < 0) throw std::runtime_error(path + ": the image module failed decoding it");
    return whole == 1;
}

ImageSize image_size(const std::string& path) {
    DrImageMessage message{};
    ImageSize size;
    const int status = image_module().read_size(path.c_str(), &size.width, &size.height, &message);
    if (status == DR_IMAGE_INPUT_ERROR)
        throw InputError(path + ": cannot read the frame: " + message.text);
    if (status != DR_IMAGE_OK) throw std::runtime_error(path + ": " + message.text);
    return size;
}

}  // namespace dr
