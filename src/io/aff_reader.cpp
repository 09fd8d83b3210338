#include "io/aff_reader.h"

#include <cctype>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <glm/gtc/matrix_transform.hpp>
#include <map>
#include <set>
#include <sstream>
#include <string_view>

#include "geom/mesh.h"
#include "io/file_checks.h"

namespace dr::aff {

glm::mat4 Node::static_matrix() const {
    glm::mat4 m = glm::translate(glm::mat4(1), translate);
    if (degrees != 0 && glm::length(axis) > 0)
        m = glm::rotate(m, glm::radians(degrees), glm::normalize(axis));
    return glm::scale(m, scale);
}

namespace {

namespace fs = std::filesystem;

// Coordinates beyond this overflow the triangle test's float edge functions (the contract).
constexpr float kMaxMagnitude = 1e18f;
// Counts are bounded by what the rest of the file can hold (checked against the tokens left),
// and by these, so that no product of a count overflows.
constexpr int64_t kMaxCount = int64_t(1) << 28;
constexpr int kMaxIncludeDepth = 64;

struct Token {
    std::string_view text;
    int line = 0;
};

// A file's words, with `{` and `}` as words of their own and comments (`#` or `%` to the end of
// the line) dropped.
std::vector<Token> tokenize(std::string_view s) {
    std::vector<Token> out;
    int line = 1;
    size_t i = 0;
    while (i < s.size()) {
        const char c = s[i];
        if (c == '\n') {
            ++line;
            ++i;
        } else if (c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v') {
            ++i;
        } else if (c == '#' || c == '%') {
            while (i < s.size() && s[i] != '\n') ++i;
        } else if (c == '{' || c == '}') {
            out.push_back({s.substr(i, 1), line});
            ++i;
        } else {
            const size_t b = i;
            while (i < s.size() && !std::isspace(static_cast<unsigned char>(s[i])) && s[i] != '{' &&
                   s[i] != '}' && s[i] != '#' && s[i] != '%')
                ++i;
            out.push_back({s.substr(b, i - b), line});
        }
    }
    return out;
}

std::string read_text(const std::string& path) {
    check_readable_file(path, "AFF file");
    std::ifstream in(path, std::ios::binary);
    std::ostringstream ss;
    ss << in.rdbuf();
    if (!in && !in.eof()) throw InputError(path + ": cannot be read");
    return ss.str();
}

class Parser;

// One file being read: its tokens and position. Blocks opened in a file close in it.
class Cursor {
  public:
    Cursor(std::string path, std::string text) : path_(std::move(path)), text_(std::move(text)) {
        tokens_ = tokenize(text_);
    }
    const std::string& path() const { return path_; }
    bool done() const { return pos_ >= tokens_.size(); }
    size_t left() const { return tokens_.size() - pos_; }
    // The line of the last word read: what an error is about.
    int line() const {
        if (tokens_.empty()) return 1;
        return pos_ > 0 ? tokens_[pos_ - 1].line : tokens_[0].line;
    }
    // The line of the next word: where what is read next starts.
    Location here() const {
        if (tokens_.empty()) return {path_, 1};
        return {path_, pos_ < tokens_.size() ? tokens_[pos_].line : tokens_.back().line};
    }
    std::string_view peek() const { return done() ? std::string_view() : tokens_[pos_].text; }

    [[noreturn]] void fail(const std::string& what) const {
        throw InputError(terminal_safe(path_) + ":" + std::to_string(line()) + ": " + what);
    }
    std::string_view next(const char* what) {
        if (done()) fail("the file ends where " + std::string(what) + " was expected");
        return tokens_[pos_++].text;
    }
    void expect(std::string_view word, const char* what) {
        const std::string_view w = next(what);
        if (w != word)
            fail("expected '" + std::string(word) + "' (" + what + "), found '" +
                 printable(std::string(w)) + "'");
    }
    bool next_is_number() const {
        if (done()) return false;
        const std::string_view w = tokens_[pos_].text;
        return !w.empty() && (std::isdigit(static_cast<unsigned char>(w[0])) || w[0] == '-' ||
                              w[0] == '+' || w[0] == '.');
    }
    float number(const char* what) {
        const std::string_view w = next(what);
        std::string_view body = w;
        if (!body.empty() && body[0] == '+') body.remove_prefix(1);
        float v = 0;
        const auto r = std::from_chars(body.data(), body.data() + body.size(), v);
        if (body.empty() || r.ec != std::errc() || r.ptr != body.data() + body.size())
            fail("expected a number (" + std::string(what) + "), found '" +
                 printable(std::string(w)) + "'");
        if (!std::isfinite(v) || std::fabs(v) > kMaxMagnitude)
            fail(std::string(what) + " " + std::string(w) + " is out of range (at most 1e18)");
        return v;
    }
    glm::vec3 vec3(const char* what) {
        glm::vec3 v;
        for (int i = 0; i < 3; ++i) v[i] = number(what);
        return v;
    }
    int64_t count(const char* what, int64_t lo, int64_t hi) {
        const std::string_view w = next(what);
        int64_t v = 0;
        const auto r = std::from_chars(w.data(), w.data() + w.size(), v);
        if (r.ec != std::errc() || r.ptr != w.data() + w.size())
            fail("expected a whole number (" + std::string(what) + "), found '" +
                 printable(std::string(w)) + "'");
        if (v < lo || v > hi)
            fail(std::string(what) + " " + std::to_string(v) + " is out of range (" +
                 std::to_string(lo) + " to " + std::to_string(hi) + ")");
        return v;
    }
    // A count of items of `per_item` tokens each that the rest of the file must hold.
    int64_t items(const char* what, int64_t lo, int64_t per_item) {
        const Location at = here();
        const int64_t n = count(what, lo, kMaxCount);
        if (n * per_item > int64_t(left()))
            throw InputError(terminal_safe(at.file) + ":" + std::to_string(at.line) + ": " + what +
                             " " + std::to_string(n) + " but the file ends after " +
                             std::to_string(left() / size_t(per_item)) + " of them");
        return n;
    }

  private:
    std::string path_, text_;
    std::vector<Token> tokens_;
    size_t pos_ = 0;
};

class Parser {
  public:
    File file;

    void read(const std::string& path, int depth) {
        const std::string canonical = canonical_path(path);
        open_.insert(canonical);
        Cursor c(path, read_text(path));
        const size_t outer_base = base_;
        base_ = blocks_.size();
        while (!c.done()) command(c, depth);
        if (blocks_.size() != base_)
            throw InputError(terminal_safe(file.nodes[size_t(blocks_.back())].where.str()) +
                             ": this block's '{' is never closed by a '}' in its file");
        base_ = outer_base;
        open_.erase(canonical);
    }

    void finish() {
        for (const KeyBlock& k : file.keys)
            if (k.name != "camera" && !x_names_.count(k.name) && !light_names_.count(k.name))
                warn("keyframes for a name that no 'x' transform has (first: '" + k.name + "' at " +
                         k.where.str() + ") are ignored",
                     "unused k");
    }

  private:
    std::vector<int32_t> blocks_;  // the open xs/x blocks, innermost last
    size_t base_ = 0;              // blocks_ below this were opened by the including files
    Material material_now_;
    int material_ = 0;  // bumped by every f/fm: a polygon run ends at a material change
    int detail_level_ = 0;
    int32_t run_ = -1, tpa_run_ = -1;  // the meshes polygons and tpa triangles are appended to
    int run_material_ = -1, tpa_material_ = -1;
    std::set<std::string> open_, warned_, x_names_, light_names_;
    std::map<std::string, size_t> key_index_;

    static std::string canonical_path(const std::string& path) {
        std::error_code ec;
        const fs::path p = fs::weakly_canonical(fs::path(path), ec);
        return (ec ? fs::path(path).lexically_normal() : p).string();
    }

    void warn(const std::string& message, const std::string& kind) {
        if (warned_.insert(kind).second) file.warnings.push_back(message);
    }

    int32_t node() const { return blocks_.empty() ? -1 : blocks_.back(); }

    void end_runs() { run_ = tpa_run_ = -1; }

    void command(Cursor& c, int depth) {
        const Location at = c.here();
        const std::string word(c.next("a command"));
        if (word == "v") return view(c);
        if (word == "b") return void(file.background = c.vec3("background colour"));
        if (word == "am") return void(file.ambient = c.vec3("ambient colour"));
        if (word == "a") return span(c);
        if (word == "l") return light(c, false);
        if (word == "la") return light(c, true);
        if (word == "f") return fill(c);
        if (word == "fm") return fill_material(c);
        if (word == "p" || word == "pp") return polygon(c, at, word == "pp");
        if (word == "tt" || word == "ttp") return textured_triangle(c, at, word == "ttp");
        if (word == "tpa") return animated_triangle(c, at);
        if (word == "m") return mesh(c, at);
        if (word == "i") return include(c, depth);
        if (word == "d") return void(detail_level_ = int(c.count("detail level", 0, 1 << 30)));
        if (word == "xs" || word == "x") return transform(c, at, word == "xs");
        if (word == "}") return close_block(c);
        if (word == "k") return keyframes(c, at);
        if (word == "c") return skip(c, 8, "cones and cylinders (c) are not rendered", "c");
        if (word == "s") return skip(c, 4, "spheres (s) are not rendered", "s");
        if (word == "{") c.fail("'{' opens no block (it must follow xs or x NAME)");
        c.fail("unknown command '" + printable(word) + "'");
    }

    void skip(Cursor& c, int numbers, const std::string& message, const std::string& kind) {
        for (int i = 0; i < numbers; ++i) c.number(kind.c_str());
        warn(message, kind);
    }

    void view(Cursor& c) {
        View& v = file.view;
        c.expect("from", "the view's from");
        v.from = c.vec3("from");
        c.expect("at", "the view's at");
        v.at = c.vec3("at");
        c.expect("up", "the view's up");
        v.up = c.vec3("up");
        c.expect("angle", "the view's angle");
        v.angle = c.number("angle");
        if (!(v.angle > 0 && v.angle < 180)) c.fail("angle must be between 0 and 180 degrees");
        c.expect("hither", "the view's hither");
        v.hither = c.number("hither");
        c.expect("resolution", "the view's resolution");
        v.width = int(c.count("resolution width", 1, 32768));
        v.height = int(c.count("resolution height", 1, 32768));
        if (glm::length(v.at - v.from) == 0) c.fail("the view's at equals its from");
        if (glm::length(glm::cross(v.at - v.from, v.up)) == 0)
            c.fail("the view's up is parallel to its direction");
        v.given = true;
    }

    void span(Cursor& c) {
        TimeSpan& s = file.span;
        s.start = c.number("start time");
        s.end = c.number("end time");
        s.frames = int(c.count("frame count", 1, 10000000));
        if (!(s.end > s.start) && s.frames > 1) c.fail("the end time must be after the start");
        s.given = true;
    }

    void light(Cursor& c, bool animated) {
        if (animated) {
            light_names_.insert(std::string(c.next("the light's name")));
            warn("animated lights (la) are rendered at their static position", "la");
        }
        PointLight l;
        l.position = c.vec3("light position");
        if (c.next_is_number()) l.color = c.vec3("light colour");
        file.lights.push_back(l);
    }

    void check_transmission(float t) {
        if (t > 0) warn("transmission (glass) in materials is not rendered", "glass");
    }

    void fill(Cursor& c) {
        const glm::vec3 rgb = c.vec3("fill colour");
        Material m;
        m.diffuse = m.ambient = rgb * c.number("Kd");
        m.specular = rgb * c.number("Ks");
        c.number("shine");
        check_transmission(c.number("transmittance"));
        c.number("index of refraction");
        set_material(m);
    }

    void fill_material(Cursor& c) {
        Material m;
        m.ambient = c.vec3("ambient colour");
        m.diffuse = c.vec3("diffuse colour");
        m.specular = c.vec3("specular colour");
        c.number("shine");
        check_transmission(c.number("transmittance"));
        c.number("index of refraction");
        set_material(m);
    }

    void set_material(const Material& m) {
        material_now_ = m;
        ++material_;
    }

    // The polygon run under the current node and material, started anew when either changed.
    Mesh& polygon_mesh(const Location& at) {
        if (run_ < 0 || run_material_ != material_ || file.meshes[size_t(run_)].node != node()) {
            run_ = int32_t(file.meshes.size());
            run_material_ = material_;
            Mesh m;
            m.node = node();
            m.material = material_now_;
            m.where = at;
            file.meshes.push_back(std::move(m));
        }
        return file.meshes[size_t(run_)];
    }

    void polygon(Cursor& c, const Location& at, bool patch) {
        const int per = patch ? 6 : 3;
        const int64_t n = c.items("vertex count", 3, per);
        Mesh& m = polygon_mesh(at);
        const uint32_t base = uint32_t(m.positions.size());
        for (int64_t i = 0; i < n; ++i) {
            m.positions.push_back(c.vec3("polygon vertex"));
            if (patch) c.vec3("polygon normal");
        }
        for (int64_t i = 1; i + 1 < n; ++i)
            m.triangles.push_back({base, base + uint32_t(i), base + uint32_t(i + 1)});
    }

    void textured_triangle(Cursor& c, const Location& at, bool patch) {
        c.next("the texture's name");
        warn("textures are not rendered (tt/ttp triangles are drawn in the material's colour)",
             "tt");
        Mesh& m = polygon_mesh(at);
        const uint32_t base = uint32_t(m.positions.size());
        for (int i = 0; i < 3; ++i) {
            m.positions.push_back(c.vec3("triangle vertex"));
            if (patch) c.vec3("triangle normal");
            c.number("texture u");
            c.number("texture v");
        }
        m.triangles.push_back({base, base + 1, base + 2});
    }

    void animated_triangle(Cursor& c, const Location& at) {
        const int64_t keys = c.items("tpa key count", 1, 19);
        if (tpa_run_ < 0 || tpa_material_ != material_ ||
            file.animated_meshes[size_t(tpa_run_)].node != node()) {
            tpa_run_ = int32_t(file.animated_meshes.size());
            tpa_material_ = material_;
            AnimatedMesh m;
            m.node = node();
            m.material = material_now_;
            m.where = at;
            file.animated_meshes.push_back(std::move(m));
        }
        AnimatedTriangle tri;
        for (int64_t k = 0; k < keys; ++k) {
            const Location key_at = c.here();
            const float t = c.number("tpa key time");
            if (!tri.times.empty() && t < tri.times.back())
                throw InputError(key_at.str() + ": tpa key times must not decrease");
            tri.times.push_back(t);
            std::array<glm::vec3, 3> corners;
            for (glm::vec3& p : corners) {
                p = c.vec3("tpa vertex");
                c.vec3("tpa normal");
            }
            tri.corners.push_back(corners);
        }
        file.animated_meshes[size_t(tpa_run_)].triangles.push_back(std::move(tri));
    }

    void mesh(Cursor& c, const Location& at) {
        end_runs();
        Mesh m;
        m.node = node();
        m.material = material_now_;
        m.where = at;
        c.expect("vertices", "a mesh starts with its vertices");
        const int64_t nv = c.items("vertex count", 0, 3);
        for (int64_t i = 0; i < nv; ++i) m.positions.push_back(c.vec3("mesh vertex"));
        bool normals = false, uvs = false;
        if (c.peek() == "normals") {
            c.next("normals");
            const int64_t nn = c.items("normal count", 0, 3);
            for (int64_t i = 0; i < nn; ++i) c.vec3("mesh normal");
            normals = true;
            m.smooth = true;
        }
        if (c.peek() == "texturecoords") {
            c.next("texturecoords");
            const int64_t nt = c.items("texture coordinate count", 0, 2);
            c.next("the texture's name");
            for (int64_t i = 0; i < 2 * nt; ++i) c.number("texture coordinate");
            warn("textures are not rendered (mesh texture coordinates are ignored)", "uv");
            uvs = true;
        }
        c.expect("triangles", "a mesh's triangles");
        const int per = 3 * (1 + int(normals) + int(uvs));
        const int64_t nt = c.items("triangle count", 0, per);
        for (int64_t i = 0; i < nt; ++i) {
            glm::uvec3 t;
            for (int k = 0; k < 3; ++k)
                t[k] = uint32_t(c.count("vertex index", 0, std::max<int64_t>(nv - 1, 0)));
            if (nv == 0) c.fail("a triangle in a mesh with no vertices");
            for (int k = 3; k < per; ++k) c.count("normal or texture index", 0, kMaxCount);
            m.triangles.push_back(t);
        }
        file.meshes.push_back(std::move(m));
    }

    void include(Cursor& c, int depth) {
        const int level = int(c.count("detail level", 0, 1 << 30));
        const std::string name(c.next("the included file's name"));
        if (level > detail_level_) return;
        end_runs();
        const fs::path target = fs::path(c.path()).parent_path() / name;
        const PathLookup l = look_up(target.string());
        if (!l.problem.empty()) c.fail("include '" + printable(name) + "': " + l.problem);
        if (!l.exists()) c.fail("include '" + printable(name) + "': no such file");
        if (open_.count(canonical_path(target.string())))
            c.fail("include '" + printable(name) + "': an include cycle (it is being read)");
        if (depth + 1 > kMaxIncludeDepth)
            c.fail("include '" + printable(name) + "': includes nest deeper than " +
                   std::to_string(kMaxIncludeDepth));
        read(target.string(), depth + 1);
        end_runs();
    }

    void transform(Cursor& c, const Location& at, bool is_static) {
        Node n;
        n.parent = node();
        n.where = at;
        if (is_static) {
            n.scale = c.vec3("xs scale");
            n.axis = c.vec3("xs rotation axis");
            n.degrees = c.number("xs rotation angle");
            n.translate = c.vec3("xs translation");
            if (n.degrees != 0 && glm::length(n.axis) == 0) c.fail("xs rotates about a zero axis");
        } else {
            n.name = std::string(c.next("the transform's name"));
            if (n.name == "{" || n.name == "}") c.fail("x needs a name before its '{'");
            x_names_.insert(n.name);
        }
        c.expect("{", "a transform's block");
        end_runs();
        blocks_.push_back(int32_t(file.nodes.size()));
        file.nodes.push_back(std::move(n));
    }

    void close_block(Cursor& c) {
        if (blocks_.size() <= base_) c.fail("'}' closes no block of this file");
        blocks_.pop_back();
        end_runs();
    }

    std::vector<TcbKey> key_list(Cursor& c, const std::string& channel, int64_t n) {
        const bool rot = channel == "rot";
        std::vector<TcbKey> keys;
        for (int64_t i = 0; i < n; ++i) {
            const Location at = c.here();
            TcbKey k;
            k.time = c.number("key time");
            k.value = c.vec3(rot ? "rotation axis" : "key value");
            if (rot) {
                k.degrees = c.number("rotation angle");
                if (glm::length(k.value) == 0) c.fail("a rotation key with a zero axis");
            }
            k.tension = c.number("tension");
            k.continuity = c.number("continuity");
            k.bias = c.number("bias");
            // BART's spline takes, for a time, the first segment in file order that ends after
            // it: keys that go back in time (the real robots files have them) are never reached
            // before the keys after them pass the latest time so far.
            if (!keys.empty() && k.time < keys.back().time) {
                warn("keys earlier than a key before them are skipped (first at " + at.str() +
                         "), as BART's spline never reaches them",
                     "rewound keys");
                continue;
            }
            keys.push_back(k);
        }
        if (keys.size() < 4) c.fail("'" + channel + "' needs at least 4 keys in time order");
        return keys;
    }

    void keyframes(Cursor& c, const Location& at) {
        KeyBlock block;
        block.name = std::string(c.next("the keyframes' name"));
        block.where = at;
        const auto seen = key_index_.find(block.name);
        // A file included twice brings its keyframes twice: the same block, read again.
        const bool again = seen != key_index_.end() &&
                           file.keys[seen->second].where.file == at.file &&
                           file.keys[seen->second].where.line == at.line;
        if (seen != key_index_.end() && !again)
            c.fail("a second 'k " + printable(block.name) + "' (the first is at " +
                   file.keys[seen->second].where.str() + ")");
        c.expect("{", "the keyframes' block");
        while (c.peek() != "}") {
            const std::string channel(c.next("transl, rot, scale or visibility"));
            if (channel == "visibility") {
                const int64_t n = c.items("visibility key count", 1, 2);
                for (int64_t i = 0; i < n; ++i) {
                    c.number("visibility time");
                    c.count("visibility flag", 0, 1);
                }
                warn("visibility keys are ignored (objects are always visible)", "visibility");
                continue;
            }
            std::vector<TcbKey>* list = channel == "transl"  ? &block.transl
                                        : channel == "rot"   ? &block.rot
                                        : channel == "scale" ? &block.scale
                                                             : nullptr;
            if (!list)
                c.fail("unknown keyframe channel '" + printable(channel) +
                       "' (expected transl, rot, scale or visibility)");
            if (!list->empty()) c.fail("a second '" + channel + "' list in 'k " + block.name + "'");
            const int per = channel == "rot" ? 8 : 7;
            const int64_t n = c.items((channel + " key count").c_str(), 4, per);
            *list = key_list(c, channel, n);
        }
        c.next("}");
        if (again) return;
        key_index_[block.name] = file.keys.size();
        file.keys.push_back(std::move(block));
    }
};

}  // namespace

File read_aff(const std::string& path) {
    Parser p;
    p.read(path, 0);
    p.finish();
    return std::move(p.file);
}

}  // namespace dr::aff
