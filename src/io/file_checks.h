#pragma once
#include <string>

namespace dr {

// The path's extension in lower case, with its dot ("" when it has none).
std::string lower_extension(const std::string& path);

// Throws InputError naming the path unless it is an existing, readable, non-empty regular file
// (a device or a pipe could be read forever);
// `kind` completes "is a directory, not a <kind>".
void check_readable_file(const std::string& path, const std::string& kind);

}  // namespace dr
