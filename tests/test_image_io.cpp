// image_complete (what verify and --resume trust) on PNG files built here chunk by chunk: the
// formats libpng decodes pass, interlaced ones included, and a file that breaks the PNG
// specification or would not decode whole fails quietly. libpng reports what it refuses on stderr
// itself and longjmps past OpenImageIO's message string, and it lets some damage through (a row
// short decodes as complete), so each case also checks that nothing reached stderr.
#include <fcntl.h>
#include <unistd.h>
#include <zlib.h>

#include <catch2/catch.hpp>
#include <cstdio>

#include "io/image_io.h"
#include "test_support.h"

using drtest::read_text;
using drtest::TempDir;

namespace {

std::string u32(uint32_t v) {
    return {char(v >> 24), char(v >> 16), char(v >> 8), char(v)};
}

std::string chunk(const std::string& type, const std::string& data) {
    const std::string body = type + data;
    const uLong crc =
        crc32(crc32(0L, Z_NULL, 0), reinterpret_cast<const Bytef*>(body.data()), uInt(body.size()));
    return u32(uint32_t(data.size())) + body + u32(uint32_t(crc));
}

std::string deflated(const std::string& raw) {
    uLongf size = compressBound(uLong(raw.size()));
    std::string out(size, '\0');
    REQUIRE(compress(reinterpret_cast<Bytef*>(out.data()), &size,
                     reinterpret_cast<const Bytef*>(raw.data()), uLong(raw.size())) == Z_OK);
    out.resize(size);
    return out;
}

struct PngSpec {
    uint32_t width, height;
    int depth, colour, channels;
    bool interlaced;
};

std::string ihdr(const PngSpec& s) {
    return chunk("IHDR", u32(s.width) + u32(s.height) + char(s.depth) + char(s.colour) + '\0' +
                             '\0' + char(s.interlaced ? 1 : 0));
}

// The filtered rows of an image of the spec (every filter type in turn, pixel bytes a pattern),
// pass by pass when interlaced.
std::string raw_rows(const PngSpec& s) {
    struct Pass {
        uint32_t x0, y0, dx, dy;
    };
    const std::vector<Pass> passes =
        s.interlaced ? std::vector<Pass>{{0, 0, 8, 8}, {4, 0, 8, 8}, {0, 4, 4, 8}, {2, 0, 4, 4},
                                         {0, 2, 2, 4}, {1, 0, 2, 2}, {0, 1, 1, 2}}
                     : std::vector<Pass>{{0, 0, 1, 1}};
    std::string raw;
    int row = 0;
    for (const Pass& p : passes) {
        const uint32_t w = s.width > p.x0 ? (s.width - p.x0 + p.dx - 1) / p.dx : 0;
        const uint32_t h = s.height > p.y0 ? (s.height - p.y0 + p.dy - 1) / p.dy : 0;
        if (w == 0) continue;
        const size_t bytes = (size_t(w) * s.depth * s.channels + 7) / 8;
        for (uint32_t y = 0; y < h; ++y, ++row) {
            raw += char(row % 5);
            // Palette indices stay below the palette's two entries: one bit set at most.
            for (size_t b = 0; b < bytes; ++b) raw += char(s.colour == 3 ? 0 : 37 * b + 11 * y);
        }
    }
    return raw;
}

const std::string kSignature = "\x89PNG\r\n\x1a\n";

std::string png(const PngSpec& s, const std::string& idat_data) {
    const std::string plte = s.colour == 3 ? chunk("PLTE", std::string(6, '\x40')) : "";
    return kSignature + ihdr(s) + plte + chunk("IDAT", idat_data) + chunk("IEND", "");
}

// image_complete on `bytes`, with whatever it wrote to stderr.
std::pair<bool, std::string> complete(TempDir& d, const std::string& bytes, const PngSpec& s) {
    const std::string path = d.write("frame.png", bytes);
    const std::string err_path = d.file("stderr.txt");
    std::fflush(stderr);
    const int saved = ::dup(2);
    const int err = ::open(err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    REQUIRE((saved >= 0 && err >= 0));
    ::dup2(err, 2);
    ::close(err);
    const bool ok = dr::image_complete(path, int(s.width), int(s.height));
    std::fflush(stderr);
    ::dup2(saved, 2);
    ::close(saved);
    return {ok, read_text(err_path)};
}

const PngSpec kRgb{7, 5, 8, 2, 3, false};

}  // namespace

TEST_CASE("image_complete: PNGs libpng decodes pass, interlaced and packed ones too", "[image]") {
    TempDir d;
    const std::vector<PngSpec> specs = {
        kRgb,
        {7, 5, 8, 2, 3, true},     // Adam7, width and height not multiples of 8
        {13, 3, 1, 0, 1, false},   // one bit per pixel: rows of two bytes
        {1, 1, 16, 6, 4, true},    // a single pixel: six of the seven passes are empty
        {9, 10, 4, 3, 1, true},    // palette
        {3, 17, 16, 4, 2, false},  // grey and alpha, 16 bits
    };
    for (const PngSpec& s : specs) {
        INFO(s.width << "x" << s.height << " depth " << s.depth << " colour " << s.colour
                     << (s.interlaced ? " interlaced" : ""));
        const auto [ok, err] = complete(d, png(s, deflated(raw_rows(s))), s);
        CHECK(ok);
        CHECK(err.empty());
    }
    // The pixel data split over several IDAT chunks, one byte in the middle one.
    const std::string data = deflated(raw_rows(kRgb));
    const std::string split = kSignature + ihdr(kRgb) + chunk("IDAT", data.substr(0, 5)) +
                              chunk("IDAT", data.substr(5, 1)) + chunk("IDAT", data.substr(6)) +
                              chunk("tEXt", std::string("Comment\0ok", 10)) + chunk("IEND", "");
    CHECK(complete(d, split, kRgb).first);
}

TEST_CASE("image_complete: a PNG against the specification or not decoding whole fails, quietly",
          "[image]") {
    TempDir d;
    const std::string raw = raw_rows(kRgb);
    const std::string data = deflated(raw);
    std::string flipped = data;
    flipped[data.size() / 2] = char(flipped[data.size() / 2] ^ 0x55);
    std::string bad_filter = raw;
    bad_filter[0] = 5;
    PngSpec depth3 = kRgb;
    depth3.depth = 3;
    const std::string head = kSignature + ihdr(kRgb);
    const std::vector<std::pair<std::string, std::string>> cases = {
        // Damaged in place, CRC made to match: the zlib stream or its Adler-32 breaks.
        {"a flipped byte of pixel data", png(kRgb, flipped)},
        {"a row's filter type 5", png(kRgb, deflated(bad_filter))},
        {"a row short", png(kRgb, deflated(raw.substr(0, raw.size() - 1)))},
        {"a row too many", png(kRgb, deflated(raw + raw.substr(0, 22)))},
        {"data after the stream's end", png(kRgb, data + "xx")},
        {"the stream cut short", png(kRgb, data.substr(0, data.size() - 4))},
        {"bit depth 3", png(depth3, data)},
        {"no IDAT", head + chunk("IEND", "")},
        {"IDAT chunks apart", head + chunk("IDAT", data.substr(0, 5)) +
                                  chunk("tEXt", std::string("a\0b", 3)) +
                                  chunk("IDAT", data.substr(5)) + chunk("IEND", "")},
        {"an unknown critical chunk",
         head + chunk("IDAT", data) + chunk("QUUX", "") + chunk("IEND", "")},
        {"a chunk type with a digit",
         head + chunk("IDAT", data) + chunk("tEX1", "") + chunk("IEND", "")},
        {"IHDR not first", kSignature + chunk("tEXt", std::string("a\0b", 3)) + ihdr(kRgb) +
                               chunk("IDAT", data) + chunk("IEND", "")},
        {"a palette image without PLTE",
         kSignature + ihdr({7, 5, 8, 3, 1, false}) +
             chunk("IDAT", deflated(raw_rows({7, 5, 8, 3, 1, false}))) + chunk("IEND", "")},
    };
    for (const auto& [what, bytes] : cases) {
        INFO(what);
        const auto [ok, err] = complete(d, bytes, kRgb);
        CHECK_FALSE(ok);
        CHECK(err.empty());
    }
    // A whole PNG of another size than the one asked for.
    CHECK_FALSE(complete(d, png(kRgb, data), {8, 5, 8, 2, 3, false}).first);
    CHECK_FALSE(complete(d, png(kRgb, data), {7, 4, 8, 2, 3, false}).first);
}
