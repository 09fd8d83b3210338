#pragma once
#include <string>
#include <vector>

#include "geom/ray.h"

namespace dr {

// One ray per line: `ox oy oz dx dy dz [tmax]`. Blank lines and `#` comments are skipped.
// Throws InputError naming the file and line of the first malformed one.
std::vector<Ray> load_rays(const std::string& path);

}  // namespace dr
