// libFuzzer target: the mesh loader (our text prechecks, then OpenMesh's readers). Every input is
// loaded under each supported extension, since the extension picks the reader.
#include "fuzz_input.h"
#include "geom/mesh.h"
#include "io/mesh_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    for (const char* ext : {".off", ".obj", ".ply", ".stl"}) {
        const drfuzz::InputFile file(data, size, ext);
        try {
            dr::load_mesh(file.path());
        } catch (const dr::InputError&) {
        }
    }
    return 0;
}
