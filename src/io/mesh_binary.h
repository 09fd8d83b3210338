#pragma once
// Strict checks of PLY and STL files before OpenMesh reads them. OpenMesh's PLY reader loops
// forever on a number it cannot parse (an ASCII "nan") and allocates whatever a header's counts
// ask for; its STL reader takes a truncated binary file for ASCII and loads an ASCII file's bad
// numbers as wrong geometry. These checks walk the whole file first and name its first problem
// (file:line for text, the element and byte offset for binary data).
#include <string>

namespace dr {

// PLY, ASCII or binary of either byte order: a well-formed header, then exactly the records it
// declares, vertex x, y, z finite and face vertex indices within the vertex count.
void check_ply_file(const std::string& path);

// STL: binary when the size is 84 + 50 × the triangle count in its header (what OpenMesh
// decides too), otherwise ASCII, whose every `vertex` needs three finite numbers.
void check_stl_file(const std::string& path);

}  // namespace dr
