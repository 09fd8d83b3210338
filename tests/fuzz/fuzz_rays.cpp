// libFuzzer target: the rays-file parser.
#include "fuzz_input.h"
#include "geom/mesh.h"
#include "io/rays_file.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const drfuzz::InputFile file(data, size, ".rays");
    try {
        dr::load_rays(file.path());
    } catch (const dr::InputError&) {
    }
    return 0;
}
