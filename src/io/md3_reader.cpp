#include "io/md3_reader.h"

#include <cstring>
#include <fstream>
#include <iterator>

namespace dr {

namespace {

class Md3Reader {
  public:
    Md3Reader(const std::string& path, int frames) : path_(path), frames_(frames) {
        std::ifstream in(path, std::ios::binary);
        bytes_.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    }

    KeyframeSet read() {
        KeyframeSet out;
        out.shapes.resize(size_t(frames_));
        const int32_t surfaces = i32(84);
        if (surfaces > 256) fail("implausible surface count");
        int64_t at = i32(100);  // ofs_surfaces
        for (int32_t s = 0; s < surfaces; ++s) at = surface(at, out);
        out.first.rest = out.shapes[0];
        return out;
    }

  private:
    // Surface header: ident, name[64], flags, num_frames (72), num_shaders, num_verts (80),
    // num_triangles (84), ofs_triangles (88), ofs_shaders, ofs_st, ofs_xyznormal (100),
    // ofs_end (104); offsets are relative to the surface.
    int64_t surface(int64_t at, KeyframeSet& out) {
        if (std::memcmp(span(at, 108), "IDP3", 4) != 0) fail("bad surface ident");
        const int64_t nv = i32(at + 80), nt = i32(at + 84), end = i32(at + 104);
        if (i32(at + 72) != frames_) fail("a surface's frame count differs from the header's");
        if (nv < 0 || nt < 0 || end < 108) fail("bad surface header");
        const char* tris = span(at + i32(at + 88), 12 * nt);
        const char* xyz = span(at + i32(at + 100), 8 * nv * frames_);
        const uint32_t base = uint32_t(out.shapes[0].size());
        for (int64_t t = 0; t < nt; ++t) {
            glm::ivec3 v;
            std::memcpy(&v, tris + 12 * t, 12);
            if (glm::any(glm::lessThan(v, glm::ivec3(0))) ||
                glm::any(glm::greaterThanEqual(v, glm::ivec3(int32_t(nv)))))
                fail("a triangle indexes a missing vertex");
            out.first.indices.push_back(glm::uvec3(v.x, v.z, v.y) + base);
        }
        for (int64_t f = 0; f < frames_; ++f)
            for (int64_t v = 0; v < nv; ++v) {
                int16_t p[3];
                std::memcpy(p, xyz + 8 * (f * nv + v), 6);
                out.shapes[size_t(f)].push_back(glm::vec3(p[0], p[2], -p[1]) / 64.f);
            }
        return at + end;
    }

    const char* span(int64_t at, int64_t n) const {
        if (at < 0 || n < 0 || at > int64_t(bytes_.size()) || n > int64_t(bytes_.size()) - at)
            fail("data lies outside the file (truncated or corrupt)");
        return bytes_.data() + at;
    }
    int32_t i32(int64_t at) const {
        int32_t v;
        std::memcpy(&v, span(at, 4), 4);
        return v;
    }
    [[noreturn]] void fail(const std::string& why) const {
        throw InputError(path_ + ": MD3 " + why);
    }

    const std::string& path_;
    int frames_;
    std::string bytes_;
};

}  // namespace

KeyframeSet read_md3(const std::string& path, int frames) {
    return Md3Reader(path, frames).read();
}

}  // namespace dr
