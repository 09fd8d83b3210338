#include "io/anim_import.h"

#include <algorithm>
#include <array>
#include <cmath>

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

}  // namespace dr
