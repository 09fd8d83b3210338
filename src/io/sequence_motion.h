#pragma once
// The animated parts of a sequence file: keyed values (`{ keys = [[time, value], ...],
// interpolation, tcb, unit }`), local transforms with keyed parts and spins, and transform groups.
// The forms are documented in docs/sequences.md; every error is an InputError naming
// file:line:column and the key.
#include <memory>
#include <string>

#include "anim/curve.h"
#include "anim/motion.h"
#include "io/toml_fields.h"

namespace dr {

// How key times in frames map onto seconds: t = (frame - first_frame) / fps, as frames do.
struct TimeBase {
    int first_frame = 0;
    double fps = 24;
};

// True when `key` is given as a keyed table (a table with `keys`).
bool is_keyed(const Fields& f, const std::string& key);

// Keyed values; `key` must be keyed (is_keyed).
anim::Keys<glm::vec3> read_vec3_keys(Fields& f, const std::string& key, const TimeBase& tb,
                                     bool nonzero = false);
anim::Keys<float> read_number_keys(Fields& f, const std::string& key, const TimeBase& tb, double lo,
                                   double hi);

// A local transform: scale, then rotate (about x, then y, then z), then translate, then the spin
// about its own axis. Fixed when nothing is keyed and there is no spin (`fixed`, composed as it
// always was), else `motion`.
struct LocalTransform {
    glm::mat4 fixed{1};
    std::shared_ptr<const anim::TransformMotion> motion;
};
LocalTransform read_local_transform(Fields& f, const TimeBase& tb);

// A spin or orbit table: `{ axis, rate, center, phase }`.
std::shared_ptr<const anim::TransformMotion> read_spin(Fields& f, const std::string& key);

}  // namespace dr
