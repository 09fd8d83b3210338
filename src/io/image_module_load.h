#pragma once
// Finding and loading the image module (io/image_module.h) the first time an image is read or
// written, so that commands that touch no image never map OpenImageIO.
#include <stdexcept>
#include <string>

#include "io/image_module.h"

namespace dr {

// The image module is missing, does not load, or was built from other sources. The CLI prints
// its one line and exits 1.
struct ModuleError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// The module's file name and the CMake target that builds it.
inline constexpr const char* kImageModuleFile = "deformray_image_io.so";
inline constexpr const char* kImageModuleTarget = "deformray_image_io";

// The module's table, loaded on the first call. It is looked for at the path given to
// set_image_module_path, else beside the running binary (/proc/self/exe), then in
// ../lib/deformray/ from there (an installed tree). Throws ModuleError. With
// DEFORMRAY_LINK_IMAGE_IO the module is linked in and nothing is loaded.
const DrImageModule& image_module();

// Where a program that does not sit beside the module (the test binary) finds it; call before
// the first image is read or written.
void set_image_module_path(const std::string& path);

}  // namespace dr
