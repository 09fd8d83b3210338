#include "io/gltf_samplers.h"

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>

#include "geom/mesh.h"
#include "io/file_checks.h"
#include "io/json.h"

namespace dr {

namespace {

// ---- The file: JSON and binary buffers.

std::string read_all(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw InputError(path + ": cannot be read");
    std::ostringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

uint32_t le32(const std::string& b, size_t at) {
    uint32_t v = 0;
    std::memcpy(&v, b.data() + at, 4);
    return v;
}

struct GltfFile {
    Json json;
    std::string bin;  // a .glb's binary chunk
};

// The file's JSON, or an InputError naming the file.
Json gltf_json(std::string_view text, const std::string& path) {
    try {
        return parse_json(text);
    } catch (const JsonError& e) {
        throw InputError(path + ": malformed glTF JSON " + e.what());
    }
}

GltfFile split_glb(const std::string& bytes, const std::string& path) {
    if (bytes.size() < 20 || le32(bytes, 4) != 2)
        throw InputError(path + ": not a glTF 2 binary file");
    const uint32_t json_length = le32(bytes, 12);
    if (le32(bytes, 16) != 0x4E4F534Au || json_length > bytes.size() - 20)
        throw InputError(path + ": the glTF binary file's JSON chunk is malformed");
    GltfFile f;
    f.json = gltf_json(std::string_view(bytes).substr(20, json_length), path);
    size_t at = 20 + size_t(json_length);
    at = (at + 3) & ~size_t(3);
    if (at + 8 <= bytes.size() && le32(bytes, at + 4) == 0x004E4942u) {
        const uint32_t n = le32(bytes, at);
        if (n > bytes.size() - at - 8) throw InputError(path + ": the binary chunk is truncated");
        f.bin = bytes.substr(at + 8, n);
    }
    return f;
}

int base64_digit(char c) {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    if (c == '+' || c == '-') return 62;
    if (c == '/' || c == '_') return 63;
    return -1;
}

std::string base64_decode(const std::string& in, size_t from) {
    std::string out;
    uint32_t acc = 0;
    int bits = 0;
    for (size_t i = from; i < in.size(); ++i) {
        const int d = base64_digit(in[i]);
        if (d < 0) continue;  // padding and line breaks
        acc = (acc << 6) | uint32_t(d);
        bits += 6;
        if (bits >= 8) {
            bits -= 8;
            out += char((acc >> bits) & 0xFF);
        }
    }
    return out;
}

std::string percent_decode(const std::string& uri) {
    std::string out;
    for (size_t i = 0; i < uri.size(); ++i)
        if (uri[i] == '%' && i + 2 < uri.size()) {
            out += char(std::strtol(uri.substr(i + 1, 2).c_str(), nullptr, 16));
            i += 2;
        } else {
            out += uri[i];
        }
    return out;
}

// Buffers by index, loaded on first use.
class Buffers {
  public:
    Buffers(const GltfFile& file, const std::string& path) : file_(file), path_(path) {}

    const std::string& get(size_t index) {
        const auto it = cache_.find(index);
        if (it != cache_.end()) return it->second;
        const Json* list = file_.json.get("buffers");
        if (!list || index >= list->items.size())
            throw InputError(path_ + ": an accessor names buffer " + std::to_string(index) +
                             ", which is missing");
        const Json* uri = list->items[index].get("uri");
        std::string data;
        if (!uri) {
            data = file_.bin;
        } else if (uri->text.rfind("data:", 0) == 0) {
            const size_t comma = uri->text.find(',');
            if (comma == std::string::npos)
                throw InputError(path_ + ": a buffer's data URI has no data");
            data = base64_decode(uri->text, comma + 1);
        } else {
            const std::filesystem::path p =
                std::filesystem::path(path_).parent_path() / percent_decode(uri->text);
            data = read_all(p.string());
        }
        return cache_.emplace(index, std::move(data)).first->second;
    }

  private:
    const GltfFile& file_;
    const std::string& path_;
    std::map<size_t, std::string> cache_;
};

double number(const Json* j, double fallback) {
    return j && j->type == Json::Type::number ? j->number : fallback;
}

// An index member, or SIZE_MAX (never a valid index) when missing, negative or not a number.
size_t index_of(const Json* j) {
    const double d = number(j, -1);
    return d >= 0 && d < 4e9 ? size_t(d) : SIZE_MAX;
}

// An accessor's floats (float, or normalised integers as glTF allows for animation outputs);
// nothing for what this reader does not take (sparse accessors, other types).
std::optional<std::vector<float>> read_accessor(const Json& root, size_t index, Buffers& buffers,
                                                int& width, const std::string& path) {
    const Json* accessors = root.get("accessors");
    const Json* views = root.get("bufferViews");
    if (!accessors || index >= accessors->items.size() || !views) return std::nullopt;
    const Json& a = accessors->items[index];
    if (a.get("sparse")) return std::nullopt;
    const Json* type = a.get("type");
    const std::map<std::string, int> widths{{"SCALAR", 1}, {"VEC2", 2}, {"VEC3", 3}, {"VEC4", 4}};
    if (!type || !widths.count(type->text)) return std::nullopt;
    width = widths.at(type->text);
    const int component = int(number(a.get("componentType"), 0));
    const std::map<int, int> sizes{{5126, 4}, {5120, 1}, {5121, 1}, {5122, 2}, {5123, 2}};
    if (!sizes.count(component)) return std::nullopt;
    const size_t size = size_t(sizes.at(component));
    const double count = number(a.get("count"), -1);
    const double view_index = number(a.get("bufferView"), -1);
    if (!(count >= 0 && count < 1e9) ||
        !(view_index >= 0 && view_index < double(views->items.size())))
        return std::nullopt;
    const Json& view = views->items[size_t(view_index)];
    const std::string& data = buffers.get(index_of(view.get("buffer")));
    const double begin = number(view.get("byteOffset"), 0) + number(a.get("byteOffset"), 0);
    const double element = double(size) * width;
    const double stride = number(view.get("byteStride"), element);
    const double view_end = number(view.get("byteOffset"), 0) + number(view.get("byteLength"), 0);
    const double last = begin + (count > 0 ? (count - 1) * stride + element : 0);
    if (begin < 0 || stride < element || last > view_end || view_end > double(data.size()))
        throw InputError(path + ": accessor " + std::to_string(index) + " reaches past its buffer");
    std::vector<float> out;
    out.reserve(size_t(count) * size_t(width));
    for (size_t e = 0; e < size_t(count); ++e)
        for (int c = 0; c < width; ++c) {
            const char* p = data.data() + size_t(begin + double(e) * stride) + size * size_t(c);
            float v = 0;
            switch (component) {
                case 5126:
                    std::memcpy(&v, p, 4);
                    break;
                case 5120:
                    v = std::max(float(int8_t(*p)) / 127.f, -1.f);
                    break;
                case 5121:
                    v = float(uint8_t(*p)) / 255.f;
                    break;
                case 5122: {
                    int16_t s;
                    std::memcpy(&s, p, 2);
                    v = std::max(float(s) / 32767.f, -1.f);
                    break;
                }
                default: {
                    uint16_t s;
                    std::memcpy(&s, p, 2);
                    v = float(s) / 65535.f;
                }
            }
            if (!std::isfinite(v)) throw InputError(path + ": an animation key is not finite");
            out.push_back(v);
        }
    return out;
}

anim::Interpolation interpolation_of(const Json* s) {
    if (!s) return anim::Interpolation::linear;
    if (s->text == "STEP") return anim::Interpolation::step;
    if (s->text == "CUBICSPLINE") return anim::Interpolation::cubic_spline;
    return anim::Interpolation::linear;
}

std::string node_name(const Json& root, int node) {
    const Json* nodes = root.get("nodes");
    if (nodes && size_t(node) < nodes->items.size()) {
        const Json* name = nodes->items[size_t(node)].get("name");
        if (name && name->type == Json::Type::string && !name->text.empty()) return name->text;
    }
    return "nodes[" + std::to_string(node) + "]";
}

std::optional<GltfChannel> read_channel(const Json& root, const Json& animation,
                                        const Json& channel, Buffers& buffers,
                                        const std::string& path) {
    const Json* target = channel.get("target");
    const Json* samplers = animation.get("samplers");
    const double s = number(channel.get("sampler"), -1);
    if (!target || !samplers || !(s >= 0 && s < double(samplers->items.size())))
        return std::nullopt;
    const Json& sampler = samplers->items[size_t(s)];
    GltfChannel c;
    const size_t node = index_of(target->get("node"));
    const Json* p = target->get("path");
    if (node > size_t(1) << 30 || !p) return std::nullopt;
    c.node = int(node);
    c.path = p->text;
    c.node_name = node_name(root, c.node);
    c.interpolation = interpolation_of(sampler.get("interpolation"));
    int in_width = 0, out_width = 0;
    auto times = read_accessor(root, index_of(sampler.get("input")), buffers, in_width, path);
    auto values = read_accessor(root, index_of(sampler.get("output")), buffers, out_width, path);
    if (!times || !values || in_width != 1 || times->empty()) return std::nullopt;
    const size_t per_key = c.interpolation == anim::Interpolation::cubic_spline ? 3 : 1;
    const size_t floats = values->size() / (times->size() * per_key);
    if (floats == 0 || floats * times->size() * per_key != values->size()) return std::nullopt;
    if (c.path != "weights" && floats != size_t(out_width)) return std::nullopt;
    c.width = int(floats);
    c.times = std::move(*times);
    c.values = std::move(*values);
    for (size_t k = 1; k < c.times.size(); ++k)
        if (c.times[k] < c.times[k - 1]) return std::nullopt;  // left to Assimp, which sorts
    return c;
}

// Key k's value (part 1 of 3 for a cubic spline; 0 and 2 are its tangents) as `width` floats.
const float* part(const GltfChannel& c, size_t k, int which) {
    const bool cubic = c.interpolation == anim::Interpolation::cubic_spline;
    const size_t at = cubic ? (3 * k + size_t(which)) : k;
    return c.values.data() + at * size_t(c.width);
}

}  // namespace

std::vector<GltfAnimation> read_gltf_animations(const std::string& path) {
    const std::string ext = lower_extension(path);
    if (ext != ".gltf" && ext != ".glb") return {};
    const std::string bytes = read_all(path);
    GltfFile file;
    if (bytes.size() >= 4 && bytes.compare(0, 4, "glTF") == 0)
        file = split_glb(bytes, path);
    else  // past a byte-order mark, which Assimp also skips
        file.json = gltf_json(
            std::string_view(bytes).substr(bytes.compare(0, 3, "\xEF\xBB\xBF") == 0 ? 3 : 0), path);
    const Json* asset = file.json.get("asset");
    const Json* version = asset ? asset->get("version") : nullptr;
    if (!version || version->text.rfind("2", 0) != 0) return {};
    Buffers buffers(file, path);
    std::vector<GltfAnimation> out;
    const Json* animations = file.json.get("animations");
    if (!animations) return out;
    for (const Json& a : animations->items) {
        GltfAnimation anim;
        const Json* name = a.get("name");
        if (name) anim.name = name->text;
        if (const Json* channels = a.get("channels"))
            for (const Json& c : channels->items)
                if (auto ch = read_channel(file.json, a, c, buffers, path))
                    anim.channels.push_back(std::move(*ch));
        out.push_back(std::move(anim));
    }
    return out;
}

const GltfChannel* find_gltf_channel(const std::vector<GltfAnimation>& animations, size_t a,
                                     const std::string& node_name, const std::string& path) {
    if (a >= animations.size()) return nullptr;
    for (const GltfChannel& c : animations[a].channels)
        if (c.node_name == node_name && c.path == path) return &c;
    return nullptr;
}

anim::Keys<glm::vec3> vec3_keys(const GltfChannel& c) {
    anim::Keys<glm::vec3> k;
    k.interpolation = c.interpolation;
    k.times = c.times;
    const auto v = [&](size_t key, int which) {
        const float* p = part(c, key, which);
        return glm::vec3(p[0], p[1], p[2]);
    };
    for (size_t i = 0; i < c.times.size(); ++i) {
        k.values.push_back(v(i, 1));
        if (c.interpolation != anim::Interpolation::cubic_spline) continue;
        k.in_tangents.push_back(v(i, 0));
        k.out_tangents.push_back(v(i, 2));
    }
    return k;
}

anim::RotationKeys rotation_keys(const GltfChannel& c) {
    anim::RotationKeys k;
    k.interpolation = c.interpolation;
    k.times = c.times;
    const auto q = [&](size_t key, int which) {
        const float* p = part(c, key, which);
        return glm::quat(p[3], p[0], p[1], p[2]);
    };
    for (size_t i = 0; i < c.times.size(); ++i) {
        const glm::quat value = q(i, 1);
        k.values.push_back(glm::dot(value, value) > 0.f ? glm::normalize(value)
                                                        : glm::quat(1, 0, 0, 0));
        if (c.interpolation != anim::Interpolation::cubic_spline) continue;
        k.in_tangents.push_back(q(i, 0));
        k.out_tangents.push_back(q(i, 2));
    }
    return k;
}

anim::Keys<std::vector<float>> weight_keys(const GltfChannel& c) {
    anim::Keys<std::vector<float>> k;
    k.interpolation = c.interpolation;
    k.times = c.times;
    const auto w = [&](size_t key, int which) {
        const float* p = part(c, key, which);
        return std::vector<float>(p, p + c.width);
    };
    for (size_t i = 0; i < c.times.size(); ++i) {
        k.values.push_back(w(i, 1));
        if (c.interpolation != anim::Interpolation::cubic_spline) continue;
        k.in_tangents.push_back(w(i, 0));
        k.out_tangents.push_back(w(i, 2));
    }
    return k;
}

}  // namespace dr
