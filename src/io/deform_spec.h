#pragma once
// The `deform` list of a sequence file's mesh: one table per deformer, checked key by key.
#include <string>

#include "anim/deformer.h"
#include "io/anim_import.h"
#include "io/toml_fields.h"

namespace dr {

struct DeformTarget {
    std::string sequence_path;                    // relative files resolve against its directory
    TriangleMesh* mesh;                           // may be replaced (explode unwelds it)
    const ImportedAnimation* imported = nullptr;  // the mesh file's own animation, if any
    // The `size` fit applied to the file's rest pose: recorded animation (clips, morph targets)
    // comes in the file's units and is mapped through it.
    glm::mat4 fit{1};
    bool mesh_sequence = false;  // the mesh changes per frame, so no per-vertex data can be fixed
};

anim::DeformerList read_deformers(Fields& mesh_fields, DeformTarget& target);

}  // namespace dr
