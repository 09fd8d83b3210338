#pragma once
// The image module's boundary: the one entry point of deformray_image_io.so (or of the library
// linked in with DEFORMRAY_LINK_IMAGE_IO) and the table it returns. Only that module links
// OpenImageIO, whose many dependencies every process would otherwise map at start-up;
// io/image_module_load.cpp loads it the first time an image is read or written. The boundary is
// plain C: no exception and no C++ object crosses it, errors come back as a status and a line.
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

// Raised whenever the table or the meaning of a function changes, so that a module built from
// other sources is refused rather than called.
#define DR_IMAGE_MODULE_ABI 1u
#define DR_IMAGE_MODULE_ENTRY "deformray_image_module"

enum DrImageStatus {
    DR_IMAGE_OK = 0,
    // Written by a writer that reports success on a full disk: the caller must read it back.
    DR_IMAGE_UNCHECKED = 1,
    DR_IMAGE_INPUT_ERROR = 2,   // InputError on the caller's side
    DR_IMAGE_OUTPUT_ERROR = 3,  // OutputError
    DR_IMAGE_INTERNAL_ERROR = 4
};

typedef struct DrImageMessage {
    char text[4096];  // one line, cut short if longer
} DrImageMessage;

typedef struct DrImageModule {
    uint32_t abi;   // DR_IMAGE_MODULE_ABI of the module's sources
    uint32_t size;  // sizeof(DrImageModule) there
    // 1 when files with this path's extension can be written, else 0; -1 on a failure.
    int (*can_write)(const char* path);
    // Encodes width x height linear RGB floats into `file` (its extension picks the format: EXR
    // and HDR keep floats, others get 8-bit sRGB), naming `shown` in any message.
    int (*write_file)(const float* rgb, int width, int height, const char* file, const char* shown,
                      DrImageMessage* message);
    // 1 when `path` decodes completely as an image of this size, else 0; -1 on a failure
    // (memory).
    int (*decodes_whole)(const char* path, int width, int height);
    // The size in `path`'s header, or DR_IMAGE_INPUT_ERROR and the reader's first line.
    int (*read_size)(const char* path, int* width, int* height, DrImageMessage* message);
} DrImageModule;

typedef const DrImageModule* (*DrImageModuleEntry)(void);
const DrImageModule* deformray_image_module(void);

#ifdef __cplusplus
}
#endif
