#include "io/keyframe_header.h"

#include <cstring>
#include <fstream>
#include <vector>

#include "geom/mesh.h"

namespace dr {

namespace {

// Frames beyond this are garbage rather than animation (Quake's own limits are 512 for MD2 and
// 1024 for MD3), and each one costs a whole import.
constexpr int32_t kMaxKeyframes = 1024;

struct HeaderLayout {
    const char* ident;
    int32_t version;
    size_t header_size, frames_at, frame_offset_at;
    int64_t frame_size_at;  // offset of a per-frame size field, or -1 when it is fixed
    int64_t fixed_frame_size;
};
// MD2: ident, version, skinwidth, skinheight, framesize, num_skins, num_xyz, num_st, num_tris,
// num_glcmds, num_frames (40), ofs_skins, ofs_st, ofs_tris, ofs_frames (56), ofs_glcmds, ofs_end.
constexpr HeaderLayout kMd2{"IDP2", 8, 68, 40, 56, 16, 0};
// MD3: ident, version, name[64], flags, num_frames (76), num_tags, num_surfaces, num_skins,
// ofs_frames (92), ...; a frame is 56 bytes (bounds, origin, radius, name).
constexpr HeaderLayout kMd3{"IDP3", 15, 108, 76, 92, -1, 56};

int32_t read_i32(const std::vector<char>& bytes, size_t at) {
    int32_t v = 0;
    std::memcpy(&v, bytes.data() + at, 4);  // both formats are little-endian, as is every target
    return v;
}

}  // namespace

bool is_keyframe_format(const std::string& ext) {
    return ext == ".md2" || ext == ".md3";
}

int keyframe_count(const std::string& path, const std::string& ext) {
    const HeaderLayout& h = ext == ".md2" ? kMd2 : kMd3;
    std::ifstream in(path, std::ios::binary | std::ios::ate);
    const int64_t size = in ? int64_t(in.tellg()) : -1;
    if (size < int64_t(h.header_size))
        throw InputError(path + ": too short for a " + ext + " header");
    std::vector<char> bytes(h.header_size);
    in.seekg(0);
    if (!in.read(bytes.data(), std::streamsize(bytes.size())))
        throw InputError(path + ": cannot read the " + ext + " header");
    if (std::memcmp(bytes.data(), h.ident, 4) != 0 || read_i32(bytes, 4) != h.version)
        throw InputError(path + ": not a " + ext + " file (bad ident or version)");
    const int64_t frames = read_i32(bytes, h.frames_at);
    const int64_t offset = read_i32(bytes, h.frame_offset_at);
    const int64_t frame_size =
        h.frame_size_at >= 0 ? read_i32(bytes, size_t(h.frame_size_at)) : h.fixed_frame_size;
    if (frames < 1 || frames > kMaxKeyframes)
        throw InputError(path + ": implausible frame count " + std::to_string(frames) +
                         " in the header");
    if (offset < int64_t(h.header_size) || frame_size <= 0 || offset + frames * frame_size > size)
        throw InputError(path + ": frames lie outside the file (truncated or corrupt)");
    return int(frames);
}

}  // namespace dr
