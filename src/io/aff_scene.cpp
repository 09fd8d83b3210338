#include "io/aff_scene.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <glm/gtc/matrix_transform.hpp>
#include <map>

#include "anim/motion.h"
#include "anim/tpa_deformer.h"
#include "io/file_checks.h"

namespace dr {

namespace {

namespace fs = std::filesystem;

// NFF lights do not fall off with distance; deformray's point lights fall off with its square.
// A light's intensity is set so that it gives its colour at the centre of the scene's bounds.
float light_intensity(const glm::vec3& light, const Aabb& world) {
    const glm::vec3 d = light - world.center();
    return std::max(glm::dot(d, d), 1e-12f);
}

// deformray shades colour * (ambient + lights): one colour per mesh. It is the material's
// diffuse colour, or for a material with none (BART's metals, which are all highlight) its
// specular colour, so that metal is not black.
glm::vec3 mesh_color(const aff::Material& m) {
    return glm::dot(m.diffuse, glm::vec3(1)) > 0 ? m.diffuse : m.specular;
}

// BART's ambient term is the material's ambient colour times `am`; deformray's is one scene
// ambient times the mesh colour. The scene's ambient is `am` times the materials' mean ambient
// (per triangle), at most 0.5, so that a scene lit mostly by `am` (the kitchen's is 2.5) keeps
// its lights' shading.
glm::vec3 scene_ambient(const aff::File& f) {
    glm::dvec3 sum(0);
    double n = 0;
    for (const aff::Mesh& m : f.meshes) {
        sum += glm::dvec3(m.material.ambient) * double(m.triangles.size());
        n += double(m.triangles.size());
    }
    for (const aff::AnimatedMesh& m : f.animated_meshes) {
        sum += glm::dvec3(m.material.ambient) * double(m.triangles.size());
        n += double(m.triangles.size());
    }
    const glm::vec3 mean = n > 0 ? glm::vec3(sum / n) : glm::vec3(1);
    return glm::min(f.ambient * mean, glm::vec3(0.5f));
}

// "file:line" of the mesh's command; a file included more than once adds "#2", "#3", ...
std::string mesh_name(const aff::Location& where, std::map<std::string, int>& seen) {
    const std::string name =
        fs::path(where.file).filename().string() + ":" + std::to_string(where.line);
    const int n = ++seen[name];
    return n == 1 ? name : name + "#" + std::to_string(n);
}

MeshObject mesh_object(const aff::Mesh& m, std::map<std::string, int>& names) {
    MeshObject obj;
    obj.name = mesh_name(m.where, names);
    obj.mesh.rest = m.positions;
    obj.mesh.indices = m.triangles;
    obj.mesh.current = obj.mesh.rest;
    obj.color = mesh_color(m.material);
    obj.smooth = m.smooth;
    prepare_mesh_object(obj);
    return obj;
}

// A mesh of tpa triangles: every triangle owns its three vertices, posed at the scene's time 0.
MeshObject animated_mesh_object(const aff::AnimatedMesh& m, float time_offset,
                                std::map<std::string, int>& names) {
    anim::TriangleKeys keys;
    MeshObject obj;
    obj.name = mesh_name(m.where, names);
    for (const aff::AnimatedTriangle& tri : m.triangles) {
        std::vector<float> times(tri.times);
        for (float& t : times) t -= time_offset;
        keys.add(times, tri.corners);
    }
    for (size_t i = 0; i < m.triangles.size(); ++i) {
        const std::array<glm::vec3, 3> c = keys.at(i, 0.f);
        const uint32_t b = uint32_t(3 * i);
        obj.mesh.rest.insert(obj.mesh.rest.end(), c.begin(), c.end());
        obj.mesh.indices.push_back({b, b + 1, b + 2});
    }
    obj.mesh.current = obj.mesh.rest;
    obj.color = mesh_color(m.material);
    obj.smooth = false;
    obj.deformers.push_back(anim::make_tpa_deformer(std::move(keys)));
    prepare_mesh_object(obj);
    return obj;
}

void set_settings(const aff::File& f, const AffOverrides& o, SequenceSettings& s) {
    s = o.settings;
    if (f.span.given) {
        if (!o.frame_count) s.frame_count = f.span.frames;
        if (!o.fps && f.span.frames > 1)
            s.fps = double(f.span.frames - 1) / double(f.span.end - f.span.start);
    }
    if (!o.size && f.view.given) {
        s.width = f.view.width;
        s.height = f.view.height;
    }
}

void set_camera(const aff::File& f, CameraSpec& cam) {
    cam.from = f.view.from;
    cam.at = f.view.at;
    cam.up = f.view.up;
    cam.fov_degrees = f.view.angle;
    cam.aspect = 0;
}

// One channel of a KeyBlock as the shared Kochanek-Bartels curve, its times moved so that the
// scene's time 0 is the file's START; [lo, hi] is where BART defines it (keys 1 .. n-2).
template <class Keys>
struct Channel {
    Keys keys;
    float lo = 0, hi = 0;
    float clamp(float t) const { return std::clamp(t, lo, hi); }
};

template <class Keys>
void set_range(Channel<Keys>& c, const std::vector<aff::TcbKey>& k, float offset) {
    c.lo = aff::first_used_time(k) - offset;
    c.hi = aff::last_used_time(k) - offset;
    c.keys.interpolation = anim::Interpolation::kochanek_bartels;
    for (const aff::TcbKey& key : k) {
        c.keys.times.push_back(key.time - offset);
        c.keys.tcb.push_back({key.tension, key.continuity, key.bias});
    }
}

Channel<anim::Keys<glm::vec3>> vec_channel(const std::vector<aff::TcbKey>& k, float offset) {
    Channel<anim::Keys<glm::vec3>> c;
    if (k.empty()) return c;
    set_range(c, k, offset);
    for (const aff::TcbKey& key : k) c.keys.values.push_back(key.value);
    return c;
}

Channel<anim::RotationKeys> rot_channel(const std::vector<aff::TcbKey>& k, float offset) {
    Channel<anim::RotationKeys> c;
    if (k.empty()) return c;
    set_range(c, k, offset);
    for (const aff::TcbKey& key : k)
        c.keys.values.push_back(
            glm::angleAxis(glm::radians(key.degrees), glm::normalize(key.value)));
    return c;
}

// BART's animated transform: translate * rotate * scale, each channel a Kochanek-Bartels spline
// held at its value at key 1 before it and at key n-2 after it; a missing channel is identity.
class BartMotion final : public anim::TransformMotion {
  public:
    BartMotion(const aff::KeyBlock& k, float offset, bool with_scale)
        : t_(vec_channel(k.transl, offset)), r_(rot_channel(k.rot, offset)) {
        if (with_scale) s_ = vec_channel(k.scale, offset);
    }
    glm::mat4 at(float t) const override {
        const glm::vec3 tr = t_.keys.empty() ? glm::vec3(0) : t_.keys.at(t_.clamp(t));
        const glm::quat ro = r_.keys.empty() ? glm::quat(1, 0, 0, 0) : r_.keys.at(r_.clamp(t));
        const glm::vec3 sc = s_.keys.empty() ? glm::vec3(1) : s_.keys.at(s_.clamp(t));
        return anim::trs_matrix(tr, ro, sc);
    }

  private:
    Channel<anim::Keys<glm::vec3>> t_;
    Channel<anim::RotationKeys> r_;
    Channel<anim::Keys<glm::vec3>> s_;
};

class FixedMotion final : public anim::TransformMotion {
  public:
    explicit FixedMotion(const glm::mat4& m) : m_(m) {}
    glm::mat4 at(float) const override { return m_; }

  private:
    glm::mat4 m_;
};

const aff::KeyBlock* find_keys(const aff::File& f, const std::string& name) {
    for (const aff::KeyBlock& k : f.keys)
        if (k.name == name) return &k;
    return nullptr;
}

// One scene node per xs/x block; an x without keyframes stays the identity.
void add_nodes(const aff::File& f, float offset, Scene& scene) {
    for (const aff::Node& n : f.nodes) {
        TransformNode node;
        node.parent = n.parent;
        if (!n.animated()) {
            node.local = n.static_matrix();
        } else if (const aff::KeyBlock* k = find_keys(f, n.name)) {
            node.motion = std::make_shared<BartMotion>(*k, offset, true);
        }
        scene.nodes.push_back(std::move(node));
    }
}

// BART's `k camera`: the viewer at the translation, looking along the rotation's -z with its y
// up (scale unused). A camera with keyed translation only keeps the view's direction and up;
// one with rotation only stays at the view's from. The view's angle stays.
void set_camera_motion(const aff::File& f, float offset, Scene& scene) {
    const aff::KeyBlock* k = find_keys(f, "camera");
    if (!k || (k->transl.empty() && k->rot.empty())) return;
    CameraMotion& m = scene.camera_motion;
    m.base = scene.camera;
    m.base.from = glm::vec3(0);
    if (k->rot.empty()) {
        m.base.at = f.view.at - f.view.from;
    } else {
        m.base.at = glm::vec3(0, 0, -1);
        m.base.up = glm::vec3(0, 1, 0);
    }
    std::shared_ptr<const anim::TransformMotion> rig =
        std::make_shared<BartMotion>(*k, offset, false);
    if (k->transl.empty())
        rig = anim::make_product_motion(
            std::make_shared<FixedMotion>(glm::translate(glm::mat4(1), f.view.from)), rig);
    m.rig = rig;
    scene.camera = camera_at(scene, node_worlds(scene.nodes, 0.f), 0.f);
}

// Whether each node moves: it or one of its ancestors has keyframes.
std::vector<bool> moving_nodes(const std::vector<TransformNode>& nodes) {
    std::vector<bool> moves(nodes.size());
    for (size_t i = 0; i < nodes.size(); ++i)
        moves[i] = nodes[i].motion || (nodes[i].parent >= 0 && moves[size_t(nodes[i].parent)]);
    return moves;
}

// An instance under nodes that never move keeps its matrix and is not posed each frame.
void add_instance(Scene& scene, uint32_t mesh, int32_t node, const std::vector<glm::mat4>& world,
                  const std::vector<bool>& moves) {
    Instance inst;
    inst.mesh = mesh;
    inst.node = node >= 0 && moves[size_t(node)] ? node : -1;
    set_transform(inst, node < 0 ? glm::mat4(1) : world[size_t(node)]);
    scene.instances.push_back(inst);
}

void print_warnings(const aff::File& f, const std::string& path) {
    for (const std::string& w : f.warnings)
        std::fprintf(stderr, "warning: %s: %s\n", terminal_safe(path).c_str(),
                     terminal_safe(w).c_str());
}

}  // namespace

Sequence aff_to_sequence(const aff::File& f, const AffOverrides& o) {
    Sequence seq;
    set_settings(f, o, seq.settings);
    Scene& scene = seq.scene;
    set_camera(f, scene.camera);
    scene.background = f.background;
    scene.ambient = scene_ambient(f);
    const float time_offset = f.span.given ? f.span.start : 0.f;
    add_nodes(f, time_offset, scene);
    set_camera_motion(f, time_offset, scene);
    const std::vector<glm::mat4> world = node_worlds(scene.nodes, 0.f);
    const std::vector<bool> moves = moving_nodes(scene.nodes);
    std::map<std::string, int> names;
    for (const aff::Mesh& m : f.meshes) {
        if (m.triangles.empty()) continue;
        add_instance(scene, uint32_t(scene.meshes.size()), m.node, world, moves);
        scene.meshes.push_back(mesh_object(m, names));
    }
    for (const aff::AnimatedMesh& m : f.animated_meshes) {
        add_instance(scene, uint32_t(scene.meshes.size()), m.node, world, moves);
        scene.meshes.push_back(animated_mesh_object(m, time_offset, names));
    }
    Aabb bounds;
    for (const Instance& inst : scene.instances)
        for (const glm::vec3& p : scene.meshes[inst.mesh].mesh.rest)
            bounds.grow(glm::vec3(inst.to_world * glm::vec4(p, 1.f)));
    for (const aff::PointLight& l : f.lights) {
        Light light;
        light.type = Light::Type::point;
        light.position = l.position;
        light.color = l.color;
        light.intensity = light_intensity(l.position, bounds);
        scene.lights.push_back(light);
    }
    scene.scale = std::max(glm::length(bounds.extent()), 1e-6f);
    return seq;
}

Sequence load_aff_sequence(const std::string& path, const AffOverrides& o) {
    const aff::File f = aff::read_aff(path);
    if (!f.view.given) throw InputError(terminal_safe(path) + ": the scene has no view (v)");
    print_warnings(f, path);
    Sequence seq = aff_to_sequence(f, o);
    if (seq.scene.meshes.empty())
        throw InputError(terminal_safe(path) + ": the scene has no triangles");
    seq.path = path;
    return seq;
}

Sequence load_aff_sequence(const std::string& path) {
    AffOverrides o;
    o.settings.pattern = "out/frame.####.png";
    return load_aff_sequence(path, o);
}

Sequence load_aff_from_sequence(Fields& root, const toml::table& doc,
                                const std::string& sequence_path, const SequenceSettings& s) {
    const std::string name = root.string("scene", "");
    fs::path aff(name);
    if (!aff.is_absolute()) aff = fs::path(sequence_path).parent_path() / aff;
    const PathLookup l = look_up(aff.string());
    if (!l.problem.empty()) root.fail("scene", "'" + aff.string() + "': " + l.problem);
    if (!l.exists()) root.fail("scene", "'" + aff.string() + "' does not exist");
    if (lower_extension(aff.string()) != ".aff")
        root.fail("scene", "'" + aff.string() + "': expected an AFF file (.aff)");
    root.finish();
    AffOverrides o;
    o.settings = s;
    const auto given = [&](const char* table, const char* key) {
        const toml::table* t = doc[table].as_table();
        return t && t->contains(key);
    };
    o.frame_count = given("frames", "count");
    o.fps = given("frames", "fps");
    o.size = given("output", "width") || given("output", "height");
    Sequence seq = load_aff_sequence(aff.string(), o);
    seq.path = sequence_path;
    return seq;
}

}  // namespace dr
