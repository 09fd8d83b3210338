// libFuzzer target: the sequence-file parser (toml++ and every key check behind it), including
// the meshes a fuzzed file generates. Mesh files it names resolve next to the input file, where
// there are none, so the missing-file path is fuzzed too.
#include "fuzz_input.h"
#include "geom/mesh.h"
#include "io/sequence.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const drfuzz::InputFile file(data, size, ".toml");
    try {
        dr::load_sequence(file.path());
    } catch (const dr::InputError&) {
    }
    return 0;
}
