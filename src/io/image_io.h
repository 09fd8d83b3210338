#pragma once
#include <string>
#include <vector>

#include "render/render.h"

namespace dr {

// Images are read and written by OpenImageIO inside the image module (io/image_module.h), loaded
// by the first call of write_image, image_complete, image_size or check_image_format; each throws
// ModuleError (io/image_module_load.h) when it cannot be loaded.

// Writes through OpenImageIO, which picks the format from the extension (.png .exr .bmp .jpg
// .tif ...). EXR and HDR keep linear floats; other formats get 8-bit sRGB. The image goes to a
// temporary file beside `path` and is renamed into place, so `path` is never half-written.
// Throws InputError naming the path. Once the frame is in place, temporary files that killed
// writers of the same frame left beside it are removed.
void write_image(const Image& image, const std::string& path);

// Temporary files beside `path` left by writers of it that died before renaming (a task killed
// mid-write). They are hidden files and never count as frames.
std::vector<std::string> partial_files(const std::string& path);

// True when `path` decodes completely as an image of the given size (what --resume trusts).
bool image_complete(const std::string& path, int width, int height);

struct ImageSize {
    int width = 0, height = 0;
};
// The size an image file's header declares (what a movie of the frames is made at). Throws
// InputError naming the path when it cannot be read.
ImageSize image_size(const std::string& path);

// Throws InputError unless OpenImageIO can write files with this path's extension.
void check_image_format(const std::string& path);

}  // namespace dr
