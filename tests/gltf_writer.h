#pragma once
// Small glTF 2 files written by the tests: accessors over one buffer embedded as base64, the rest
// of the JSON given by the test.
#include <algorithm>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

namespace drtest {

class GltfWriter {
  public:
    // A float accessor of `components` per element (1, 3 or 4); returns its index.
    int floats(const std::vector<float>& v, int components) {
        const int view = append(v.data(), v.size() * sizeof(float));
        const size_t count = v.size() / size_t(components);
        std::string a = "{\"bufferView\":" + std::to_string(view) +
                        ",\"componentType\":5126,\"count\":" + std::to_string(count) +
                        ",\"type\":\"" + type(components) + "\"";
        if (components == 1 || components == 3) a += bounds(v, components);
        accessors_.push_back(a + "}");
        return int(accessors_.size() - 1);
    }

    int indices(const std::vector<uint16_t>& v) {
        const int view = append(v.data(), v.size() * sizeof(uint16_t));
        accessors_.push_back("{\"bufferView\":" + std::to_string(view) +
                             ",\"componentType\":5123,\"count\":" + std::to_string(v.size()) +
                             ",\"type\":\"SCALAR\"}");
        return int(accessors_.size() - 1);
    }

    // Writes the file: `members` are the JSON object's other members (scene, nodes, meshes,
    // animations), without the enclosing braces.
    void write(const std::string& path, const std::string& members) const {
        std::string json = "{\"asset\":{\"version\":\"2.0\"}," + members + ",\"buffers\":[{";
        json += "\"byteLength\":" + std::to_string(bytes_.size());
        json += ",\"uri\":\"data:application/octet-stream;base64," + base64(bytes_) + "\"}]";
        json += ",\"bufferViews\":[" + join(views_) + "],\"accessors\":[" + join(accessors_) + "]}";
        std::ofstream(path, std::ios::binary) << json;
    }

    // The same as a binary .glb: the JSON chunk, then the buffer as the binary chunk.
    void write_glb(const std::string& path, const std::string& members) const {
        std::string json = "{\"asset\":{\"version\":\"2.0\"}," + members +
                           ",\"buffers\":[{\"byteLength\":" + std::to_string(bytes_.size()) +
                           "}],\"bufferViews\":[" + join(views_) + "],\"accessors\":[" +
                           join(accessors_) + "]}";
        while (json.size() % 4) json += ' ';
        std::string bin = bytes_;
        while (bin.size() % 4) bin.push_back('\0');
        std::string out = "glTF";
        const auto u32 = [&](uint32_t v) { out.append(reinterpret_cast<const char*>(&v), 4); };
        u32(2);
        u32(uint32_t(12 + 8 + json.size() + 8 + bin.size()));
        u32(uint32_t(json.size()));
        u32(0x4E4F534Au);
        out += json;
        u32(uint32_t(bin.size()));
        u32(0x004E4942u);
        out += bin;
        std::ofstream(path, std::ios::binary) << out;
    }

  private:
    int append(const void* data, size_t n) {
        while (bytes_.size() % 4) bytes_.push_back('\0');
        views_.push_back("{\"buffer\":0,\"byteOffset\":" + std::to_string(bytes_.size()) +
                         ",\"byteLength\":" + std::to_string(n) + "}");
        bytes_.append(static_cast<const char*>(data), n);
        return int(views_.size() - 1);
    }

    static std::string type(int components) {
        return components == 1 ? "SCALAR" : components == 3 ? "VEC3" : "VEC4";
    }

    static std::string bounds(const std::vector<float>& v, int c) {
        std::vector<float> lo(v.begin(), v.begin() + c), hi = lo;
        for (size_t i = 0; i < v.size(); ++i) {
            lo[i % size_t(c)] = std::min(lo[i % size_t(c)], v[i]);
            hi[i % size_t(c)] = std::max(hi[i % size_t(c)], v[i]);
        }
        const auto list = [](const std::vector<float>& x) {
            std::string s;
            for (float f : x) s += (s.empty() ? "" : ",") + std::to_string(f);
            return "[" + s + "]";
        };
        return ",\"min\":" + list(lo) + ",\"max\":" + list(hi);
    }

    static std::string join(const std::vector<std::string>& parts) {
        std::string s;
        for (const auto& p : parts) s += (s.empty() ? "" : ",") + p;
        return s;
    }

    static std::string base64(const std::string& in) {
        static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        std::string out;
        for (size_t i = 0; i < in.size(); i += 3) {
            uint32_t n = uint32_t(uint8_t(in[i])) << 16;
            if (i + 1 < in.size()) n |= uint32_t(uint8_t(in[i + 1])) << 8;
            if (i + 2 < in.size()) n |= uint32_t(uint8_t(in[i + 2]));
            out += k[(n >> 18) & 63];
            out += k[(n >> 12) & 63];
            out += i + 1 < in.size() ? k[(n >> 6) & 63] : '=';
            out += i + 2 < in.size() ? k[n & 63] : '=';
        }
        return out;
    }

    std::string bytes_;
    std::vector<std::string> views_, accessors_;
};

}  // namespace drtest
