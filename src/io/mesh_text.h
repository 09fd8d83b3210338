#pragma once
// Strict checks of text mesh formats before OpenMesh reads them. OpenMesh's ASCII readers do not
// check that numbers parse (after a bad one they go on with stale values) and its OFF reader
// does not skip comments, so a bad file would load as wrong geometry. These checks name the file
// and line of the first problem; the OFF check also hands back the text without comments.
#include <string>

namespace dr {

// ASCII OFF, plain or flavoured ([ST][C][N]OFF): counts, every coordinate finite, every face's
// indices in range, and as many vertex and face lines as the header says. Returns the file as
// plain OFF, without comments, blank lines or the flavours' extras, for OpenMesh to read: its own
// reader misreads comments, counts on the header line and colours given as floats, and then
// allocates or loops on whatever counts it found.
std::string checked_off_text(const std::string& path);

// OBJ: every `v` line has three finite numbers and every `f` line has corners, each referring to
// a vertex defined so far (1-based, or negative counting back). Returns the positions and faces
// alone, as absolute indices, for OpenMesh to read: its reader asserts (aborting the process)
// on a face line it finds no corner in, such as one with a comment or a NUL byte.
std::string checked_obj_text(const std::string& path);

}  // namespace dr
