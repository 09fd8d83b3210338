#pragma once
// Sequence files (TOML): a scene, its animation and how to render it. Every key is documented in
// docs/sequences.md; unknown keys, wrong types and out-of-range values are errors that name
// file:line:column and the key.
#include <string>

#include "bvh/build.h"
#include "scene/scene.h"

namespace dr {

struct SequenceSettings {
    int frame_count = 1;
    int first_frame = 0;  // frames are numbered first_frame .. first_frame + frame_count - 1
    double fps = 24;
    std::string pattern = "out/frame.####.png";
    int width = 800, height = 600, samples = 1;
    BuildOptions build;
    std::string policy = "volume:1.5+every:20";

    int last_frame() const { return first_frame + frame_count - 1; }
    // Time of a frame in seconds: deformation is a pure function of it.
    float time_of(int frame) const { return float((frame - first_frame) / fps); }
};

struct Sequence {
    std::string path;
    SequenceSettings settings;
    Scene scene;
};

// Loads and checks a sequence file and every mesh it names. Throws InputError.
Sequence load_sequence(const std::string& path);

// Throws InputError, naming `where`, when the sequence's shutter blurs but a mesh cannot be
// blurred (a mesh sequence, whose files hold only whole frames).
void check_shutter(const Sequence& seq, const std::string& where);

}  // namespace dr
