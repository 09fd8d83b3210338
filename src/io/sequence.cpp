#include "io/sequence.h"

#include "io/file_checks.h"

#include <cmath>
#include <filesystem>
#include <functional>
#include <glm/gtc/matrix_transform.hpp>
#include <map>
#include <set>

#include "io/aff_scene.h"
#include "io/deform_spec.h"
#include "io/frame_pattern.h"
#include "io/mesh_io.h"
#include "io/sequence_motion.h"
#include "io/toml_fields.h"
#include "policy/policy.h"

namespace dr {

namespace {

namespace fs = std::filesystem;

fs::path resolve(const std::string& sequence_path, const std::string& file) {
    fs::path p(file);
    return p.is_absolute() ? p : fs::path(sequence_path).parent_path() / p;
}

// What a [[meshes]] entry's source yields: a mesh, and the file's own animation when it has one.
struct MeshSource {
    TriangleMesh mesh;
    std::optional<ImportedAnimation> imported;
    std::string sequence_pattern;  // mesh sequences: one file per frame
};

fs::path existing_file(Fields& f, const std::string& key, const fs::path& path,
                       const std::string& text) {
    const PathLookup l = look_up(path.string());
    if (!l.problem.empty()) f.fail(key, "'" + path.string() + "': " + l.problem);
    if (!l.exists()) {
        const std::string hint = text.find("assets/") != std::string::npos
                                     ? " (run tools/get-meshes.sh to fetch it)"
                                     : "";
        f.fail(key, "'" + path.string() + "' does not exist" + hint);
    }
    return path;
}

// Generated and subdivided meshes stop here: a few characters of a sequence file could otherwise
// ask for billions of triangles (a fuzzer found an icosphere of level 10 taking minutes). Larger
// meshes come from files.
constexpr double kMaxGeneratedTriangles = double(1 << 22);

void check_generated_size(Fields& f, const std::string& key, double triangles) {
    if (triangles > kMaxGeneratedTriangles)
        f.fail(key, "would make " + std::to_string(uint64_t(triangles)) +
                        " triangles; generated meshes are limited to " +
                        std::to_string(uint64_t(kMaxGeneratedTriangles)) +
                        " (load a larger mesh from a file)");
}

TriangleMesh read_generated(Fields& f) {
    if (f.has("box")) {
        const glm::vec3 s = f.vec3("box", glm::vec3(1));
        if (s.x <= 0 || s.y <= 0 || s.z <= 0) f.fail("box", "sizes must be positive");
        return make_box(s.x, s.y, s.z);
    }
    if (f.has("icosphere")) {
        Fields g = f.table("icosphere");
        TriangleMesh m = make_icosphere(g.integer("level", 3, 0, 8));
        const float r = float(g.number("radius", 1, 1e-9, kBig));
        for (auto& p : m.rest) p *= r;
        m.current = m.rest;
        g.finish();
        return m;
    }
    if (f.has("plane")) {
        Fields g = f.table("plane");
        const float w = float(g.number("width", 1, 1e-9, kBig));
        const float h = float(g.number("height", 1, 1e-9, kBig));
        const int nu = g.integer("nu", 32, 1, 1 << 15), nv = g.integer("nv", 32, 1, 1 << 15);
        check_generated_size(f, "plane", 2.0 * nu * nv);
        g.finish();
        return make_plane(w, h, uint32_t(nu), uint32_t(nv));
    }
    Fields g = f.table("torus");
    const float major = float(g.number("major", 1, 1e-9, kBig));
    const float minor = float(g.number("minor", 0.3, 1e-9, kBig));
    const int nu = g.integer("nu", 64, 3, 1 << 16), nv = g.integer("nv", 32, 3, 1 << 16);
    check_generated_size(f, "torus", 2.0 * nu * nv);
    g.finish();
    return make_torus(major, minor, uint32_t(nu), uint32_t(nv));
}

MeshSource read_mesh_source(Fields& f, const SequenceSettings& settings,
                            const std::string& sequence_path) {
    const int sources = f.has("file") + f.has("box") + f.has("icosphere") + f.has("torus") +
                        f.has("plane") + f.has("sequence");
    if (sources != 1)
        f.fail_table("needs exactly one of file, sequence, box, icosphere, torus or plane");
    MeshSource src;
    if (f.has("sequence")) {
        const std::string text = f.string("sequence", "");
        src.sequence_pattern = resolve(sequence_path, text).string();
        const FramePattern pattern(src.sequence_pattern);
        if (!pattern.has_frame_field()) f.fail("sequence", "needs a frame field (#### or %04d)");
        // Every frame's file must be there before anything renders.
        for (int frame = settings.first_frame; frame <= settings.last_frame(); ++frame)
            existing_file(f, "sequence", pattern.path(frame), text);
        try {
            src.mesh = load_mesh(pattern.path(settings.first_frame));
        } catch (const InputError& e) {
            f.fail("sequence", e.what());
        }
        return src;
    }
    if (!f.has("file")) {
        src.mesh = read_generated(f);
        return src;
    }
    const std::string text = f.string("file", "");
    const fs::path path = existing_file(f, "file", resolve(sequence_path, text), text);
    try {
        if (is_animation_file(path.string())) {
            src.imported = import_animation(path.string());
            src.mesh = src.imported->mesh;
        } else {
            src.mesh = load_mesh(path.string());
        }
    } catch (const InputError& e) {
        f.fail("file", e.what());
    }
    return src;
}

// The map that centres the rest pose on the origin and scales its largest extent to `size`.
glm::mat4 fit_to_size(const TriangleMesh& m, float size) {
    Aabb box;
    for (const auto& p : m.rest) box.grow(p);
    const glm::vec3 e = box.extent();
    const float largest = std::max({e.x, e.y, e.z});
    if (largest <= 0) return glm::mat4(1);
    return glm::scale(glm::mat4(1), glm::vec3(size / largest)) *
           glm::translate(glm::mat4(1), -box.center());
}

void transform_points(std::vector<glm::vec3>& points, const glm::mat4& m) {
    for (auto& p : points) p = glm::vec3(m * glm::vec4(p, 1.f));
}

// Mesh sequences load one file per frame, placed by the same fit as the first.
std::function<TriangleMesh(int)> frame_loader(const std::string& pattern_text,
                                              const glm::mat4& fit) {
    return [pattern = FramePattern(pattern_text), fit](int frame) {
        TriangleMesh m = load_mesh(pattern.path(frame));
        transform_points(m.rest, fit);
        m.current = m.rest;
        return m;
    };
}

MeshObject read_mesh(Fields f, const SequenceSettings& settings, const std::string& sequence_path) {
    MeshObject obj;
    obj.name = f.required_string("name");
    const bool is_box = f.has("box");
    MeshSource src = read_mesh_source(f, settings, sequence_path);
    obj.mesh = std::move(src.mesh);
    if (f.has("subdivide")) {
        if (src.imported || !src.sequence_pattern.empty())
            f.fail("subdivide", "cannot be used with an animated file or a mesh sequence");
        const int levels = f.integer("subdivide", 0, 0, 6);
        check_generated_size(f, "subdivide",
                             double(obj.mesh.triangle_count()) * std::pow(4.0, levels));
        obj.mesh = loop_subdivide(obj.mesh, levels, f.name("subdivide"));
    }
    glm::mat4 fit(1);
    if (f.has("size")) fit = fit_to_size(obj.mesh, float(f.number("size", 1, 1e-9, kBig)));
    transform_points(obj.mesh.rest, fit);
    obj.mesh.current = obj.mesh.rest;
    obj.color = f.color("color", obj.color);
    const std::string normals = f.string("normals", is_box ? "face" : "smooth");
    if (normals != "smooth" && normals != "face")
        f.fail("normals", "expected \"smooth\" or \"face\"");
    obj.smooth = normals == "smooth";
    DeformTarget target{sequence_path, &obj.mesh, src.imported ? &*src.imported : nullptr, fit,
                        !src.sequence_pattern.empty()};
    obj.deformers = read_deformers(f, target);
    if (!src.sequence_pattern.empty()) obj.frame_source = frame_loader(src.sequence_pattern, fit);
    f.finish();
    prepare_mesh_object(obj);
    return obj;
}

Light read_light(Fields f, const TimeBase& tb, LightMotion& motion) {
    Light l;
    const std::string type = f.string("type", "direct");
    l.color = f.color("color", glm::vec3(1));
    l.intensity = float(f.number("intensity", 1, 0, kBig));
    if (type == "direct" || type == "sun") {
        l.type = Light::Type::direct;
        if (is_keyed(f, "direction")) motion.direction = read_vec3_keys(f, "direction", tb, true);
        const glm::vec3 d = motion.direction.empty() ? f.vec3("direction", glm::vec3(0, 1, 0))
                                                     : motion.direction.values[0];
        if (glm::length(d) == 0) f.fail("direction", "must not be zero");
        l.direction = glm::normalize(d);
        l.color *= l.intensity;
    } else if (type == "point") {
        l.type = Light::Type::point;
        if (is_keyed(f, "position")) motion.position = read_vec3_keys(f, "position", tb);
        l.position =
            motion.position.empty() ? f.vec3("position", glm::vec3(0)) : motion.position.values[0];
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
    try {
        FramePattern{s.pattern};
    } catch (const InputError& e) {
        out.fail("pattern", e.what());
    }
    s.width = out.integer("width", s.width, 1, 32768);
    s.height = out.integer("height", s.height, 1, 32768);
    s.samples = out.integer("samples", s.samples, 1, 65536);
    out.finish();
    Fields bvh = root.table("bvh");
    const std::string builder = bvh.string("builder", to_string(s.build.strategy));
    try {
        s.build.strategy = parse_split_strategy(builder);
    } catch (const InputError&) {
        bvh.fail("builder", "'" + builder + "': expected \"midpoint\", \"sah\" or \"lbvh\"");
    }
    s.build.leaf_size = bvh.integer("leaf_size", s.build.leaf_size, 1, 255);
    s.build.sah_bins = bvh.integer("bins", s.build.sah_bins, 2, 256);
    s.policy = bvh.string("policy", s.policy);
    try {
        RebuildPolicy::parse(s.policy);
    } catch (const InputError& e) {
        bvh.fail("policy", e.what());
    }
    bvh.finish();
}

// The nodes of [[groups]], by name.
struct GroupNodes {
    std::map<std::string, int32_t> node_of;
    int32_t find(Fields& f, const std::string& key) const {
        const std::string name = f.string(key, "");
        const auto it = node_of.find(name);
        if (it == node_of.end()) f.fail(key, "no group named '" + name + "'");
        return it->second;
    }
};

// Groups may name parents listed after them; their nodes are made parents first.
GroupNodes read_groups(Fields& root, Scene& scene, const TimeBase& tb) {
    std::vector<Fields> tables = root.tables("groups");
    std::vector<std::string> names, parents;
    std::vector<LocalTransform> locals;
    std::map<std::string, size_t> index;
    for (Fields& f : tables) {
        names.push_back(f.required_string("name"));
        if (!index.emplace(names.back(), index.size()).second)
            f.fail("name", "two groups are named '" + names.back() + "'");
        parents.push_back(f.string("parent", ""));
        locals.push_back(read_local_transform(f, tb));
        f.finish();
    }
    for (size_t i = 0; i < tables.size(); ++i)
        if (!parents[i].empty() && !index.count(parents[i]))
            tables[i].fail("parent", "no group named '" + parents[i] + "'");
    // Each group's ancestors are made first, walking up (not recursing: chains may be long).
    GroupNodes out;
    std::vector<int> state(tables.size(), 0);  // 1: on the walk being made, 2: made
    for (size_t first = 0; first < tables.size(); ++first) {
        std::vector<size_t> walk;
        for (size_t i = first; state[i] != 2;) {
            if (state[i] == 1)
                tables[i].fail(
                    "parent", "groups are their own ancestors: a cycle through '" + names[i] + "'");
            state[i] = 1;
            walk.push_back(i);
            if (parents[i].empty()) break;
            i = index[parents[i]];
        }
        for (auto it = walk.rbegin(); it != walk.rend(); ++it) {
            const size_t i = *it;
            const int32_t parent = parents[i].empty() ? -1 : out.node_of[parents[i]];
            out.node_of[names[i]] = int32_t(scene.nodes.size());
            scene.nodes.push_back({parent, locals[i].fixed, locals[i].motion});
            state[i] = 2;
        }
    }
    return out;
}

void read_camera_vec3(Fields& c, const std::string& key, const TimeBase& tb, glm::vec3& value,
                      anim::Keys<glm::vec3>& keys) {
    if (!is_keyed(c, key)) {
        value = c.vec3(key, value);
        return;
    }
    keys = read_vec3_keys(c, key, tb);
    value = keys.values[0];
}

// camera.shutter = [open, close] in frames relative to the frame's time, and camera.motion_steps.
void read_shutter(Fields& c, Shutter& shutter) {
    shutter.steps = c.integer("motion_steps", shutter.steps, 2, kMaxMotionSteps);
    const toml::node* n = c.node("shutter");
    if (!n) return;
    const toml::array* a = n->as_array();
    if (!a || a->size() != 2) c.fail("shutter", "expected [open, close], an array of 2 numbers");
    double v[2];
    for (size_t i = 0; i < 2; ++i) {
        const std::optional<double> x = (*a)[i].value<double>();
        if (!x || !std::isfinite(*x)) c.fail("shutter", "expected [open, close], 2 finite numbers");
        if (std::abs(*x) > kMaxShutterFrames)
            c.fail("shutter", "open and close are in frames from the frame's time, from -" +
                                  std::to_string(kMaxShutterFrames) + " to " +
                                  std::to_string(kMaxShutterFrames));
        v[i] = *x;
    }
    if (v[1] < v[0]) c.fail("shutter", "close must not come before open");
    shutter.open = float(v[0]);
    shutter.close = float(v[1]);
}

void read_camera(Fields c, Scene& scene, const TimeBase& tb, const GroupNodes& groups) {
    CameraSpec& cam = scene.camera;
    CameraMotion& m = scene.camera_motion;
    if (is_keyed(c, "fov")) {
        m.fov = read_number_keys(c, "fov", tb, 1e-3, 179.9);
        cam.fov_degrees = m.fov.values[0];
    } else {
        cam.fov_degrees = float(c.number("fov", cam.fov_degrees, 1e-3, 179.9));
    }
    cam.aspect = float(c.number("aspect", 0, 0, 1e6));
    read_camera_vec3(c, "from", tb, cam.from, m.from);
    read_camera_vec3(c, "at", tb, cam.at, m.at);
    read_camera_vec3(c, "up", tb, cam.up, m.up);
    if (c.has("orbit") && c.has("parent"))
        c.fail("orbit", "cannot be used with camera.parent (give the group a spin instead)");
    if (c.has("orbit")) m.rig = read_spin(c, "orbit");
    if (c.has("parent")) m.rig_node = groups.find(c, "parent");
    read_shutter(c, scene.shutter);
    m.base = cam;
    if (!m.moves()) {
        if (glm::length(cam.at - cam.from) == 0) c.fail("at", "must differ from camera.from");
        if (glm::length(glm::cross(cam.at - cam.from, cam.up)) == 0)
            c.fail("up", "must not be parallel to the view direction");
    }
    c.finish();
}

// A moving camera must see somewhere at every frame it renders.
void check_camera_motion(const Fields& root, const Scene& scene, const SequenceSettings& s) {
    if (!scene.camera_motion.moves()) return;
    for (int frame = s.first_frame; frame <= s.last_frame(); ++frame) {
        const float t = s.time_of(frame);
        const CameraSpec c = camera_at(scene, node_worlds(scene.nodes, t), t);
        const char* what = glm::length(c.at - c.from) == 0 ? "camera.at equals camera.from"
                           : glm::length(glm::cross(c.at - c.from, c.up)) == 0
                               ? "camera.up is parallel to the view direction"
                           : !(c.fov_degrees > 0 && c.fov_degrees < 180)
                               ? "camera.fov is outside (0, 180) degrees"
                               : nullptr;
        if (what)
            throw InputError(location(root.file(), root.raw().get("camera")->source()) +
                             ": camera: at frame " + std::to_string(frame) +
                             " (t = " + std::to_string(t) + " s) " + what);
    }
}

void read_instances(Fields& root, Scene& scene, const TimeBase& tb, const GroupNodes& groups) {
    std::map<std::string, uint32_t> by_name;
    for (uint32_t i = 0; i < scene.meshes.size(); ++i) by_name[scene.meshes[i].name] = i;
    std::vector<bool> placed(scene.meshes.size(), false);
    for (const Instance& inst : scene.instances) placed[inst.mesh] = true;  // a file's scene
    for (Fields& f : root.tables("instances")) {
        const std::string mesh = f.required_string("mesh");
        auto it = by_name.find(mesh);
        if (it == by_name.end()) f.fail("mesh", "no mesh named '" + mesh + "'");
        Instance inst;
        inst.mesh = it->second;
        const LocalTransform local = read_local_transform(f, tb);
        set_transform(inst, local.fixed);
        const int32_t parent = f.has("parent") ? groups.find(f, "parent") : -1;
        if (local.motion || parent >= 0) {
            inst.node = int32_t(scene.nodes.size());
            scene.nodes.push_back({parent, local.fixed, local.motion});
        }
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
    if (lower_extension(path) == ".aff") return load_aff_sequence(path);
    check_readable_file(path, "sequence file");
    toml::table doc;
    try {
        doc = toml::parse_file(path);
    } catch (const toml::parse_error& e) {
        throw InputError(location(path, e.source()) + ": " + std::string(e.description()));
    }
    Sequence seq;
    seq.path = path;
    Fields root(doc, path, "");
    read_settings(root, seq.settings);
    // Like mesh files, a relative output pattern is relative to the sequence file.
    seq.settings.pattern = resolve(path, seq.settings.pattern).lexically_normal().string();
    if (root.has("scene")) return load_aff_from_sequence(root, doc, path, seq.settings);
    const TimeBase tb{seq.settings.first_frame, seq.settings.fps};
    const GroupNodes groups = read_groups(root, seq.scene, tb);
    read_camera(root.table("camera"), seq.scene, tb, groups);
    seq.scene.shutter.fps = seq.settings.fps;
    Fields render = root.table("render");
    seq.scene.ambient = render.color("ambient", seq.scene.ambient);
    seq.scene.background = render.color("background", seq.scene.background);
    render.finish();
    for (Fields& l : root.tables("lights")) {
        LightMotion motion{uint32_t(seq.scene.lights.size()), {}, {}};
        seq.scene.lights.push_back(read_light(std::move(l), tb, motion));
        if (!motion.direction.empty() || !motion.position.empty())
            seq.scene.light_motions.push_back(std::move(motion));
    }
    std::set<std::string> names;
    for (Fields& m : root.tables("meshes")) {
        if (read_scene_file(m, path, seq.scene)) continue;  // scene = true: meshes and instances
        const Fields where = m;
        MeshObject obj = read_mesh(std::move(m), seq.settings, path);
        if (!names.insert(obj.name).second)
            where.fail("name", "two meshes are named '" + obj.name + "'");
        seq.scene.meshes.push_back(std::move(obj));
    }
    if (seq.scene.meshes.empty())
        throw InputError(path + ": meshes: the sequence has no meshes ([[meshes]] tables)");
    read_instances(root, seq.scene, tb, groups);
    root.finish();
    check_camera_motion(root, seq.scene, seq.settings);
    check_shutter(seq, location(path, root.raw().get("camera") ? root.raw().get("camera")->source()
                                                               : doc.source()) +
                           ": camera.shutter");
    pose_scene(seq.scene, seq.settings.time_of(seq.settings.first_frame));
    Aabb world;
    for (const Instance& inst : seq.scene.instances)
        for (const glm::vec3& p : seq.scene.meshes[inst.mesh].mesh.rest)
            world.grow(glm::vec3(inst.to_world * glm::vec4(p, 1.f)));
    seq.scene.scale = std::max(glm::length(world.extent()), 1e-6f);
    return seq;
}

// Mesh sequences are refused under a shutter: their files are frames, with nothing between them
// to blur over, and a file of another topology within a shutter would leave no motion to blur.
void check_shutter(const Sequence& seq, const std::string& where) {
    if (!seq.scene.shutter.blurs()) return;
    for (const MeshObject& obj : seq.scene.meshes)
        if (obj.frame_source)
            throw InputError(where + ": motion blur needs deformers, but mesh '" + obj.name +
                             "' is a mesh sequence, whose files hold only whole frames");
}

}  // namespace dr
