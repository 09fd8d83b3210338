// libFuzzer target: the AFF reader and its conversion to a scene, posed at two times so that the
// keyframe splines and the tpa deformer run on whatever the file gives. Includes resolve next to
// the input file, where there are none (or the input itself: a cycle).
#include "anim/deformer.h"
#include "fuzz_input.h"
#include "geom/mesh.h"
#include "io/sequence.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const drfuzz::InputFile file(data, size, ".aff");
    try {
        dr::Sequence seq = dr::load_sequence(file.path());
        for (float t : {0.f, 1.5f}) {
            dr::pose_scene(seq.scene, t);
            for (dr::MeshObject& obj : seq.scene.meshes)
                dr::anim::deform(obj.mesh.rest, obj.rest_info, obj.deformers, t, obj.mesh.current);
        }
    } catch (const dr::InputError&) {
    }
    return 0;
}
