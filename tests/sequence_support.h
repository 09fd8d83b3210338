#pragma once
// What the tests of sequence files share.
#include <string>

#include "geom/mesh.h"
#include "io/sequence.h"

namespace drtest {

// The one line that loading a sequence file fails with, or "<no error>".
inline std::string load_error(const std::string& path) {
    try {
        dr::load_sequence(path);
    } catch (const dr::InputError& e) {
        return e.what();
    }
    return "<no error>";
}

}  // namespace drtest
