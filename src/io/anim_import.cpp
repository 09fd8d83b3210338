#include "io/anim_import.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <glm/gtc/matrix_transform.hpp>

#include "io/assimp_import.h"
#include "io/file_checks.h"
#include "io/keyframe_header.h"
#include "io/md3_reader.h"
#include "io/vertex_weld.h"

namespace dr {

namespace {

// MD2 keyframes come through Assimp, MD3 keyframes from io/md3_reader. Welding looks at every
// keyframe's positions, so two copies of a vertex join only if they move alike.
ImportedAnimation import_keyframed(const std::string& path, const std::string& ext, float fps) {
    const int frames = keyframe_count(path, ext);
    KeyframeSet set = ext == ".md2" ? read_md2(path, frames) : read_md3(path, frames);
    std::vector<anim::VertexWeights> no_weights;
    weld_vertices(set.first, no_weights, &set.shapes);
    auto track = std::make_shared<anim::KeyframeTrack>();
    for (int f = 0; f < frames; ++f) track->times.push_back(float(f) / fps);
    set.first.rest = set.shapes[0];
    track->shapes = std::move(set.shapes);
    ImportedAnimation result;
    result.mesh = std::move(set.first);
    result.keyframes = std::move(track);
    return result;
}

// A file's clip of node keys played on sequence time.
class PlayedMotion final : public anim::TransformMotion {
  public:
    PlayedMotion(std::shared_ptr<const anim::TransformMotion> inner, const anim::Playback& p,
                 float duration)
        : inner_(std::move(inner)), playback_(p), duration_(duration) {}
    glm::mat4 at(float t) const override { return inner_->at(playback_.clip_time(t, duration_)); }

  private:
    std::shared_ptr<const anim::TransformMotion> inner_;
    anim::Playback playback_;
    float duration_;
};

int scene_clip_index(Fields& f, const ImportedScene& s) {
    if (!f.has("clip")) return s.clips.empty() ? -1 : 0;
    const toml::node* n = f.node("clip");
    if (n->is_integer()) {
        const int64_t i = *n->value<int64_t>();
        if (i < 0 || size_t(i) >= s.clips.size())
            f.fail("clip", "no clip number " + std::to_string(i) + " (the file has " +
                               std::to_string(s.clips.size()) + ")");
        return int(i);
    }
    const std::optional<std::string> name = n->value<std::string>();
    if (!name) f.fail("clip", "expected a clip name or number");
    std::string known;
    for (size_t i = 0; i < s.clips.size(); ++i) {
        if (s.clips[i].name == *name) return int(i);
        known += (known.empty() ? "" : ", ") + s.clips[i].name;
    }
    f.fail("clip", "no clip named '" + *name +
                       "' (the file has: " + (known.empty() ? "none" : known) + ")");
}

// The centring and scaling that gives the scene's rest pose largest extent `size`.
glm::mat4 fit_scene(const ImportedScene& s, const std::vector<glm::mat4>& worlds, float size) {
    Aabb box;
    for (const auto& [mesh, node] : s.placements)
        for (const glm::vec3& p : s.meshes[mesh].rest)
            box.grow(glm::vec3(worlds[size_t(node)] * glm::vec4(p, 1.f)));
    const glm::vec3 e = box.extent();
    const float largest = std::max({e.x, e.y, e.z});
    if (!(largest > 0.f)) return glm::mat4(1);
    return glm::scale(glm::mat4(1), glm::vec3(size / largest)) *
           glm::translate(glm::mat4(1), -box.center());
}

// The file's nodes after a root holding `fit`, with the clip's motions.
std::vector<TransformNode> scene_nodes(const ImportedScene& s, int clip,
                                       const anim::Playback& playback, const glm::mat4& fit,
                                       int32_t base) {
    std::vector<TransformNode> out(s.nodes.size() + 1);
    out[0].local = fit;
    for (size_t i = 0; i < s.nodes.size(); ++i) {
        out[i + 1].parent = base + 1 + s.nodes[i].parent;  // a file root's parent is the root
        out[i + 1].local = s.nodes[i].local;
    }
    if (clip < 0) return out;
    const NodeClip& c = s.clips[size_t(clip)];
    for (const NodeChannel& ch : c.channels)
        out[size_t(ch.node) + 1].motion = std::make_shared<PlayedMotion>(
            anim::make_trs_motion(ch.translate, ch.rotate, ch.scale), playback, c.duration);
    return out;
}

void finish(TriangleMesh& mesh, const std::string& path) {
    if (mesh.indices.empty()) throw InputError(path + ": has no triangles");
    mesh.current = mesh.rest;
    check_mesh(mesh, path);
}

}  // namespace

bool is_animation_file(const std::string& path) {
    static const std::array<const char*, 7> kExtensions{".x",   ".fbx", ".gltf", ".glb",
                                                        ".dae", ".md2", ".md3"};
    const std::string ext = lower_extension(path);
    return std::any_of(kExtensions.begin(), kExtensions.end(),
                       [&](const char* e) { return ext == e; });
}

bool has_clip_animation(const ImportedAnimation& imported) {
    return imported.skin || imported.keyframes || imported.morph;
}

std::unique_ptr<anim::Deformer> make_clip_deformer(const ImportedAnimation& imported, int clip,
                                                   const anim::Playback& playback) {
    const std::vector<glm::vec3>& rest = imported.mesh.rest;
    if (imported.morph && imported.skin)
        return anim::make_morph_skinning(imported.morph, imported.skin, clip, playback, rest);
    if (imported.morph) return anim::make_morph(imported.morph, clip, playback, rest);
    if (imported.skin) return anim::make_skinning(imported.skin, clip, playback, rest);
    return anim::make_keyframes(imported.keyframes, playback);
}

ImportedAnimation import_animation(const std::string& path, float keyframe_fps) {
    if (!(keyframe_fps > 0.f) || !std::isfinite(keyframe_fps))
        throw InputError(path + ": keyframe rate must be a positive number of frames per second");
    check_readable_file(path, "animation file");
    const std::string ext = lower_extension(path);
    try {
        ImportedAnimation result = is_keyframe_format(ext)
                                       ? import_keyframed(path, ext, keyframe_fps)
                                       : import_with_assimp(path);
        finish(result.mesh, path);
        return result;
    } catch (const std::bad_alloc&) {
        throw InputError(path + ": too large to import (out of memory)");
    }
}

namespace {

ImportedScene import_scene_file(Fields& f, const std::string& sequence_path) {
    std::filesystem::path path(f.string("file", ""));
    if (path.is_relative()) path = std::filesystem::path(sequence_path).parent_path() / path;
    try {
        check_readable_file(path.string(), "scene file");
        return import_scene_with_assimp(path.string());
    } catch (const InputError& e) {
        f.fail("file", e.what());
    } catch (const std::bad_alloc&) {
        f.fail("file", path.string() + ": too large to import (out of memory)");
    }
}

// The file's meshes as "NAME/MESH", meshes of one name told apart by number.
void add_scene_meshes(ImportedScene& imported, const std::string& name, const glm::vec3& color,
                      bool smooth, Scene& scene) {
    for (size_t m = 0; m < imported.meshes.size(); ++m) {
        MeshObject obj;
        obj.name = name + "/" + imported.mesh_names[m];
        if (std::find(imported.mesh_names.begin(), imported.mesh_names.begin() + ptrdiff_t(m),
                      imported.mesh_names[m]) != imported.mesh_names.begin() + ptrdiff_t(m))
            obj.name += "#" + std::to_string(m);
        obj.mesh = std::move(imported.meshes[m]);
        obj.color = color;
        obj.smooth = smooth;
        prepare_mesh_object(obj);
        scene.meshes.push_back(std::move(obj));
    }
}

// One instance per mesh of a node, placed where the nodes are at t = 0.
void add_scene_instances(const ImportedScene& imported, uint32_t mesh_base, int32_t node_base,
                         Scene& scene) {
    const std::vector<glm::mat4> worlds = node_worlds(scene.nodes, 0.f);
    for (const auto& [mesh, node] : imported.placements) {
        Instance inst;
        inst.mesh = mesh_base + mesh;
        inst.node = node_base + 1 + node;
        set_transform(inst, worlds[size_t(inst.node)]);
        scene.instances.push_back(inst);
    }
}

}  // namespace

bool read_scene_file(Fields& f, const std::string& sequence_path, Scene& scene) {
    if (!f.has("scene") || !f.boolean("scene", false)) return false;
    const std::string name = f.required_string("name");
    if (!f.has("file")) f.fail("scene", "needs a file whose scene to play");
    for (const char* key :
         {"deform", "subdivide", "box", "icosphere", "torus", "plane", "sequence"})
        if (f.has(key)) f.fail(key, "cannot be used with scene = true");
    ImportedScene imported = import_scene_file(f, sequence_path);
    anim::Playback playback;
    playback.rate = float(f.number("rate", 1, -kBig, kBig));
    playback.loop = f.boolean("loop", true);
    const int clip = scene_clip_index(f, imported);
    glm::mat4 fit(1);
    if (f.has("size")) {  // fitted to the pose at t = 0, the first frame's
        const std::vector<glm::mat4> first =
            node_worlds(scene_nodes(imported, clip, playback, fit, 0), 0.f);
        fit = fit_scene(imported, {first.begin() + 1, first.end()},
                        float(f.number("size", 1, 1e-9, kBig)));
    }
    const glm::vec3 color = f.color("color", glm::vec3(0.8f));
    const std::string normals = f.string("normals", "smooth");
    if (normals != "smooth" && normals != "face")
        f.fail("normals", "expected \"smooth\" or \"face\"");
    f.finish();
    const int32_t node_base = int32_t(scene.nodes.size());
    const std::vector<TransformNode> nodes = scene_nodes(imported, clip, playback, fit, node_base);
    scene.nodes.insert(scene.nodes.end(), nodes.begin(), nodes.end());
    const uint32_t mesh_base = uint32_t(scene.meshes.size());
    add_scene_meshes(imported, name, color, normals == "smooth", scene);
    add_scene_instances(imported, mesh_base, node_base, scene);
    return true;
}

}  // namespace dr
