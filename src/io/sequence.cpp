#include "io/sequence.h"

#include <toml++/toml.h>

#include <filesystem>
#include <glm/gtc/matrix_transform.hpp>
#include <map>
#include <set>

#include "io/mesh_io.h"

namespace dr {

namespace {

namespace fs = std::filesystem;

std::string at(const std::string& file, const toml::source_region& src) {
    return file + ":" + std::to_string(src.begin.line) + ":" + std::to_string(src.begin.column);
}

// A table being read: remembers which keys were read, so that leftovers are reported as unknown
// keys, and turns every type or range problem into an InputError with file:line:column and the
// key's full dotted name.
class Fields {
  public:
    Fields(const toml::table& t, std::string file, std::string prefix)
        : t_(t), file_(std::move(file)), prefix_(std::move(prefix)) {}

    bool has(const std::string& key) const { return t_.contains(key); }
    std::string name(const std::string& key) const {
        return prefix_.empty() ? key : prefix_ + "." + key;
    }
    [[noreturn]] void fail(const std::string& key, const std::string& what) const {
        const toml::node* n = t_.get(key);
        throw InputError(at(file_, n ? n->source() : t_.source()) + ": " + name(key) + ": " + what);
    }
    [[noreturn]] void fail_table(const std::string& what) const {
        throw InputError(at(file_, t_.source()) + ": " + (prefix_.empty() ? "" : prefix_ + ": ") +
                         what);
    }
    const toml::node* node(const std::string& key) {
        used_.insert(key);
        return t_.get(key);
    }

    double number(const std::string& key, double fallback, double lo, double hi) {
        const toml::node* n = node(key);
        if (!n) return fallback;
        std::optional<double> v = n->value<double>();
        if (!v || !(n->is_integer() || n->is_floating_point())) fail(key, "expected a number");
        if (!std::isfinite(*v) || *v < lo || *v > hi)
            fail(key, "expected a number from " + fmt(lo) + " to " + fmt(hi) + ", got " + fmt(*v));
        return *v;
    }
    int integer(const std::string& key, int fallback, int lo, int hi) {
        const toml::node* n = node(key);
        if (!n) return fallback;
        if (!n->is_integer()) fail(key, "expected a whole number");
        const int64_t v = *n->value<int64_t>();
        if (v < lo || v > hi)
            fail(key, "expected a whole number from " + std::to_string(lo) + " to " +
                          std::to_string(hi) + ", got " + std::to_string(v));
        return int(v);
    }
    std::string string(const std::string& key, const std::string& fallback) {
        const toml::node* n = node(key);
        if (!n) return fallback;
        if (!n->is_string()) fail(key, "expected a string");
        return *n->value<std::string>();
    }
    std::string required_string(const std::string& key) {
        if (!has(key)) fail_table(name(key) + " is required");
        return string(key, "");
    }
    bool boolean(const std::string& key, bool fallback) {
        const toml::node* n = node(key);
        if (!n) return fallback;
        if (!n->is_boolean()) fail(key, "expected true or false");
        return *n->value<bool>();
    }
    glm::vec3 vec3(const std::string& key, glm::vec3 fallback) {
        const toml::node* n = node(key);
        if (!n) return fallback;
        const toml::array* a = n->as_array();
        if (!a || a->size() != 3) fail(key, "expected an array of 3 numbers");
        glm::vec3 v;
        for (int i = 0; i < 3; ++i) {
            std::optional<double> x = (*a)[size_t(i)].value<double>();
            if (!x || !std::isfinite(*x)) fail(key, "expected an array of 3 finite numbers");
            v[i] = float(*x);
        }
        return v;
    }
    // A colour: [r, g, b] or one number for grey; non-negative.
    glm::vec3 color(const std::string& key, glm::vec3 fallback) {
        const toml::node* n = t_.get(key);
        glm::vec3 c =
            n && !n->is_array() ? glm::vec3(float(number(key, 0, 0, 1e6))) : vec3(key, fallback);
        if (c.x < 0 || c.y < 0 || c.z < 0) fail(key, "colour components must not be negative");
        return c;
    }
    Fields table(const std::string& key) {
        const toml::node* n = node(key);
        static const toml::table empty;
        if (!n) return Fields(empty, file_, name(key));
        if (!n->is_table()) fail(key, "expected a table");
        return Fields(*n->as_table(), file_, name(key));
    }
    // Each element of an array of tables, as Fields named key[i].
    std::vector<Fields> tables(const std::string& key) {
        std::vector<Fields> out;
        const toml::node* n = node(key);
        if (!n) return out;
        const toml::array* a = n->as_array();
        if (!a) fail(key, "expected an array of tables ([[" + key + "]] or [{...}, ...])");
        for (size_t i = 0; i < a->size(); ++i) {
            const toml::table* t = (*a)[i].as_table();
            if (!t)
                throw InputError(at(file_, (*a)[i].source()) + ": " + name(key) + "[" +
                                 std::to_string(i) + "]: expected a table");
            out.emplace_back(*t, file_, name(key) + "[" + std::to_string(i) + "]");
        }
        return out;
    }
    // Reports the first key that nothing read.
    void finish() const {
        for (const auto& [k, v] : t_)
            if (!used_.count(std::string(k.str())))
                throw InputError(at(file_, v.source()) + ": " + name(std::string(k.str())) +
                                 ": unknown key");
    }
    const std::string& file() const { return file_; }
    const toml::table& raw() const { return t_; }

  private:
    static std::string fmt(double v) {
        char buf[32];
        std::snprintf(buf, sizeof buf, "%g", v);
        return buf;
    }
    const toml::table& t_;
    std::string file_, prefix_;
    std::set<std::string> used_;
};

constexpr double kBig = 1e30;

int axis(Fields& f, const std::string& key, const std::string& fallback) {
    const int a = anim::axis_index(f.string(key, fallback));
    if (a < 0) f.fail(key, "expected \"x\", \"y\" or \"z\"");
    return a;
}

std::unique_ptr<anim::Deformer> read_deformer(Fields f) {
    const std::string type = f.required_string("type");
    std::unique_ptr<anim::Deformer> d;
    if (type == "wave") {
        anim::WaveParams p;
        p.amplitude = float(f.number("amplitude", p.amplitude, -kBig, kBig));
        p.wavelength = float(f.number("wavelength", p.wavelength, 1e-9, kBig));
        p.speed = float(f.number("speed", p.speed, -kBig, kBig));
        p.along = axis(f, "along", "x");
        p.displace = axis(f, "displace", "y");
        d = anim::make_wave(p);
    } else if (type == "twist") {
        anim::TwistParams p;
        p.rate = float(f.number("rate", p.rate, -kBig, kBig));
        p.frequency = float(f.number("frequency", p.frequency, 0, kBig));
        p.axis = axis(f, "axis", "y");
        d = anim::make_twist(p);
    } else {
        f.fail("type", "unknown deformer '" + type + "' (expected wave or twist)");
    }
    f.finish();
    return d;
}

fs::path resolve(const std::string& sequence_path, const std::string& file) {
    fs::path p(file);
    return p.is_absolute() ? p : fs::path(sequence_path).parent_path() / p;
}

TriangleMesh read_mesh_source(Fields& f, const std::string& sequence_path) {
    const int sources = f.has("file") + f.has("box") + f.has("icosphere") + f.has("torus");
    if (sources != 1) f.fail_table("needs exactly one of file, box, icosphere or torus");
    if (f.has("box")) {
        const glm::vec3 s = f.vec3("box", glm::vec3(1));
        if (s.x <= 0 || s.y <= 0 || s.z <= 0) f.fail("box", "sizes must be positive");
        return make_box(s.x, s.y, s.z);
    }
    if (f.has("icosphere")) {
        Fields g = f.table("icosphere");
        TriangleMesh m = make_icosphere(g.integer("level", 3, 0, 10));
        const float r = float(g.number("radius", 1, 1e-9, kBig));
        for (auto& p : m.rest) p *= r;
        m.current = m.rest;
        g.finish();
        return m;
    }
    if (f.has("torus")) {
        Fields g = f.table("torus");
        const float major = float(g.number("major", 1, 1e-9, kBig));
        const float minor = float(g.number("minor", 0.3, 1e-9, kBig));
        const int nu = g.integer("nu", 64, 3, 1 << 16), nv = g.integer("nv", 32, 3, 1 << 16);
        g.finish();
        return make_torus(major, minor, uint32_t(nu), uint32_t(nv));
    }
    const std::string file = f.string("file", "");
    const fs::path path = resolve(sequence_path, file);
    if (!fs::exists(path)) {
        std::string hint = file.find("assets/") != std::string::npos
                               ? " (run tools/get-meshes.sh to fetch the scanned meshes)"
                               : "";
        f.fail("file", "'" + path.string() + "' does not exist" + hint);
    }
    try {
        return load_mesh(path.string());
    } catch (const InputError& e) {
        f.fail("file", e.what());
    }
}

// Centres the rest pose on the origin and scales it so that its largest extent is `size`.
void fit_to_size(TriangleMesh& m, float size) {
    Aabb box;
    for (const auto& p : m.rest) box.grow(p);
    const glm::vec3 e = box.extent();
    const float largest = std::max({e.x, e.y, e.z});
    if (largest <= 0) return;
    const glm::vec3 c = box.center();
    for (auto& p : m.rest) p = (p - c) * (size / largest);
    m.current = m.rest;
}

MeshObject read_mesh(Fields f, const std::string& sequence_path) {
    MeshObject obj;
    obj.name = f.required_string("name");
    const bool is_box = f.has("box");
    obj.mesh = read_mesh_source(f, sequence_path);
    if (f.has("subdivide"))
        obj.mesh = loop_subdivide(obj.mesh, f.integer("subdivide", 0, 0, 6), f.name("subdivide"));
    if (f.has("size")) fit_to_size(obj.mesh, float(f.number("size", 1, 1e-9, kBig)));
    obj.color = f.color("color", obj.color);
    const std::string normals = f.string("normals", is_box ? "face" : "smooth");
    if (normals != "smooth" && normals != "face")
        f.fail("normals", "expected \"smooth\" or \"face\"");
    obj.smooth = normals == "smooth";
    for (Fields& d : f.tables("deform")) obj.deformers.push_back(read_deformer(std::move(d)));
    f.finish();
    prepare_mesh_object(obj);
    return obj;
}

glm::mat4 read_transform(Fields& f) {
    glm::mat4 m(1);
    m = glm::translate(m, f.vec3("translate", glm::vec3(0)));
    glm::vec3 angles(0);
    if (f.has("rotate")) {
        const toml::node* n = f.raw().get("rotate");
        if (n->is_array()) {
            angles = f.vec3("rotate", angles);
        } else {
            Fields r = f.table("rotate");
            angles = {float(r.number("x", 0, -kBig, kBig)), float(r.number("y", 0, -kBig, kBig)),
                      float(r.number("z", 0, -kBig, kBig))};
            r.finish();
        }
    }
    // Applied to points in the order scale, x, y, z rotation, translation.
    m = glm::rotate(m, angles.z, glm::vec3(0, 0, 1));
    m = glm::rotate(m, angles.y, glm::vec3(0, 1, 0));
    m = glm::rotate(m, angles.x, glm::vec3(1, 0, 0));
    glm::vec3 scale(1);
    if (f.has("scale")) {
        const toml::node* n = f.raw().get("scale");
        scale = n->is_array() ? f.vec3("scale", scale)
                              : glm::vec3(float(f.number("scale", 1, -kBig, kBig)));
        if (scale.x == 0 || scale.y == 0 || scale.z == 0) f.fail("scale", "must not be zero");
    }
    return glm::scale(m, scale);
}

Light read_light(Fields f) {
    Light l;
    const std::string type = f.string("type", "direct");
    l.color = f.color("color", glm::vec3(1));
    l.intensity = float(f.number("intensity", 1, 0, kBig));
    if (type == "direct" || type == "sun") {
        l.type = Light::Type::direct;
        const glm::vec3 d = f.vec3("direction", glm::vec3(0, 1, 0));
        if (glm::length(d) == 0) f.fail("direction", "must not be zero");
        l.direction = glm::normalize(d);
        l.color *= l.intensity;
    } else if (type == "point") {
        l.type = Light::Type::point;
        l.position = f.vec3("position", glm::vec3(0));
    } else {
        f.fail("type", "unknown light type '" + type + "' (expected direct or point)");
    }
    f.finish();
    return l;
}

void read_settings(Fields& root, SequenceSettings& s) {
    Fields frames = root.table("frames");
    s.frame_count = frames.integer("count", s.frame_count, 1, 10000000);
    s.first_frame = frames.integer("start", s.first_frame, 0, 100000000);
    s.fps = frames.number("fps", s.fps, 1e-6, 1e6);
    frames.finish();
    Fields out = root.table("output");
    s.pattern = out.string("pattern", s.pattern);
    s.width = out.integer("width", s.width, 1, 32768);
    s.height = out.integer("height", s.height, 1, 32768);
    s.samples = out.integer("samples", s.samples, 1, 65536);
    out.finish();
    Fields bvh = root.table("bvh");
    try {
        s.build.strategy = parse_split_strategy(bvh.string("builder", to_string(s.build.strategy)));
    } catch (const InputError& e) {
        bvh.fail("builder", "expected \"midpoint\" or \"sah\"");
    }
    s.build.leaf_size = bvh.integer("leaf_size", s.build.leaf_size, 1, 255);
    s.build.sah_bins = bvh.integer("bins", s.build.sah_bins, 2, 256);
    s.policy = bvh.string("policy", s.policy);
    bvh.finish();
}

void read_camera(Fields c, CameraSpec& cam) {
    cam.fov_degrees = float(c.number("fov", cam.fov_degrees, 1e-3, 179.9));
    cam.aspect = float(c.number("aspect", 0, 0, 1e6));
    cam.from = c.vec3("from", cam.from);
    cam.at = c.vec3("at", cam.at);
    cam.up = c.vec3("up", cam.up);
    if (glm::length(cam.at - cam.from) == 0) c.fail("at", "must differ from camera.from");
    if (glm::length(glm::cross(cam.at - cam.from, cam.up)) == 0)
        c.fail("up", "must not be parallel to the view direction");
    c.finish();
}

void read_instances(Fields& root, Scene& scene) {
    std::map<std::string, uint32_t> by_name;
    for (uint32_t i = 0; i < scene.meshes.size(); ++i) by_name[scene.meshes[i].name] = i;
    std::vector<bool> placed(scene.meshes.size(), false);
    for (Fields& f : root.tables("instances")) {
        const std::string mesh = f.required_string("mesh");
        auto it = by_name.find(mesh);
        if (it == by_name.end()) f.fail("mesh", "no mesh named '" + mesh + "'");
        Instance inst;
        inst.mesh = it->second;
        set_transform(inst, read_transform(f));
        f.finish();
        placed[inst.mesh] = true;
        scene.instances.push_back(inst);
    }
    // A mesh that no instance places appears once, where it is.
    for (uint32_t m = 0; m < scene.meshes.size(); ++m)
        if (!placed[m]) {
            Instance inst;
            inst.mesh = m;
            set_transform(inst, glm::mat4(1));
            scene.instances.push_back(inst);
        }
}

}  // namespace

Sequence load_sequence(const std::string& path) {
    if (!fs::exists(path)) throw InputError(path + ": no such sequence file");
    if (fs::is_directory(path)) throw InputError(path + ": is a directory, not a sequence file");
    toml::table doc;
    try {
        doc = toml::parse_file(path);
    } catch (const toml::parse_error& e) {
        throw InputError(at(path, e.source()) + ": " + std::string(e.description()));
    }
    Sequence seq;
    seq.path = path;
    Fields root(doc, path, "");
    read_settings(root, seq.settings);
    // Like mesh files, a relative output pattern is relative to the sequence file.
    seq.settings.pattern = resolve(path, seq.settings.pattern).lexically_normal().string();
    read_camera(root.table("camera"), seq.scene.camera);
    Fields render = root.table("render");
    seq.scene.ambient = render.color("ambient", seq.scene.ambient);
    seq.scene.background = render.color("background", seq.scene.background);
    render.finish();
    for (Fields& l : root.tables("lights")) seq.scene.lights.push_back(read_light(std::move(l)));
    std::set<std::string> names;
    for (Fields& m : root.tables("meshes")) {
        MeshObject obj = read_mesh(std::move(m), path);
        if (!names.insert(obj.name).second)
            throw InputError(path + ": meshes: two meshes are named '" + obj.name + "'");
        seq.scene.meshes.push_back(std::move(obj));
    }
    if (seq.scene.meshes.empty())
        throw InputError(path + ": meshes: the sequence has no meshes ([[meshes]] tables)");
    read_instances(root, seq.scene);
    root.finish();
    Aabb world;
    for (const Instance& inst : seq.scene.instances)
        for (const glm::vec3& p : seq.scene.meshes[inst.mesh].mesh.rest)
            world.grow(glm::vec3(inst.to_world * glm::vec4(p, 1.f)));
    seq.scene.scale = std::max(glm::length(world.extent()), 1e-6f);
    return seq;
}

}  // namespace dr
