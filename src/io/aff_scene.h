#pragma once
// An AFF file (aff_reader.h) as a sequence: its meshes as mesh objects placed by instances, its
// transform blocks as the scene's transform nodes, its view and `k camera` as the camera, its
// lights, background and ambient, and frames from its `a` line.
//
// Times: the scene's time 0 is the file's START, and frames run from START to END inclusive, so
// fps = (FRAMES - 1) / (END - START) (BART's step between frames).
#include <string>

#include "io/aff_reader.h"
#include "io/sequence.h"
#include "io/toml_fields.h"

namespace dr {

// What a sequence file naming an AFF scene sets; the rest comes from the AFF file.
struct AffOverrides {
    SequenceSettings settings;  // the sequence file's settings (defaults where it says nothing)
    bool frame_count = false, fps = false, size = false;
};

// `deformray render scene.aff`: frames, resolution and camera from the file; images go to
// out/frame.####.png under the working directory. Prints the reader's warnings to stderr.
Sequence load_aff_sequence(const std::string& path);
Sequence load_aff_sequence(const std::string& path, const AffOverrides& overrides);

// A sequence file with `scene = "file.aff"`: only [frames], [output] and [bvh] may accompany it.
// `settings` is what the file's tables gave (read_settings), `doc` the whole file.
Sequence load_aff_from_sequence(Fields& root, const toml::table& doc,
                                const std::string& sequence_path, const SequenceSettings& settings);

// The conversion alone, for tests: warnings are left in `file`.
Sequence aff_to_sequence(const aff::File& file, const AffOverrides& overrides);

}  // namespace dr
