#pragma once
// Recorded animation: skinned characters with skeletal clips and shape keys (.x, .fbx, .gltf,
// .glb, .dae), per-vertex keyframed characters (.md2, .md3), and scenes of rigid parts moved by
// their nodes. Assimp reads all but MD3 (io/assimp_import.h), which has a reader of its own
// (io/md3_reader.h); both kinds are welded (io/vertex_weld.h).
#include <memory>
#include <string>
#include <vector>

#include "anim/keyframes.h"
#include "anim/morph.h"
#include "anim/skinning.h"
#include "geom/mesh.h"
#include "io/toml_fields.h"
#include "scene/scene.h"

namespace dr {

// Positions are in scene space (node transforms applied) and welded: vertices that move alike in
// every frame are shared, so smooth normals show no seams. A skinned file whose node rest pose
// is its bind pose skins to `mesh.rest` (up to rounding) at that pose. In a file with a skin, a
// mesh without bones is bound rigidly to its node's joint, so node animation carries it.
struct ImportedAnimation {
    TriangleMesh mesh;  // every mesh of the file, merged, rest pose (MD2/MD3: keyframe 0)
    std::shared_ptr<const anim::Skin> skin;  // joints, clips, weights; null without bones or
                                             // node animation
    std::shared_ptr<const anim::KeyframeTrack> keyframes;  // per-vertex frames; null without
    // Shape keys in scene space, offsets from `mesh.rest`; null without. Its clip i and the
    // skin's clip i are the file's animation i.
    std::shared_ptr<const anim::Morph> morph;
    std::vector<std::string> clip_names;  // skeletal or shape-key clips, in file order
};

// True when the file has animation that `clip` can play.
bool has_clip_animation(const ImportedAnimation& imported);

// The deformer playing clip `clip` (an index into clip_names; ignored for per-vertex frames):
// skinning, shape keys, or both (shape keys first, then the skin moves the result).
std::unique_ptr<anim::Deformer> make_clip_deformer(const ImportedAnimation& imported, int clip,
                                                   const anim::Playback& playback);

// True for the extensions above: files whose own animation a mesh can play.
bool is_animation_file(const std::string& path);

// Throws InputError naming the file when it is missing, unreadable, corrupt or has no triangles.
// `keyframe_fps` sets the time between per-vertex keyframes (MD2 and MD3 have no timing of
// their own): keyframe i is at i / keyframe_fps seconds. Clips keep the file's timing (ticks
// per second, 25 when the file gives none).
ImportedAnimation import_animation(const std::string& path, float keyframe_fps = 10.f);

// A sequence's [[meshes]] table with `scene = true` names a file (.gltf, .glb, .fbx, .dae, .x)
// played as a scene of instances: each of its meshes becomes a mesh named "NAME/MESH", each of
// its nodes a TransformNode (under one root node holding the `size` fit) whose motion is its
// channel's keys in clip `clip`, and each mesh of a node an instance of that node, so the file's
// rigid moving parts move as it animates them. Keys: name, file, scene, size, color, normals,
// clip, rate, loop. Returns false, reading nothing else, for a table without `scene = true`.
bool read_scene_file(Fields& f, const std::string& sequence_path, Scene& scene);

}  // namespace dr
