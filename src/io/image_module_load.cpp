#include "io/image_module_load.h"

#include <dlfcn.h>

#include <filesystem>
#include <mutex>
#include <vector>

namespace dr {

namespace {

namespace fs = std::filesystem;

std::mutex& path_mutex() {
    static std::mutex m;
    return m;
}

std::string& chosen_path() {
    static std::string path;
    return path;
}

std::string rebuild_hint() {
    return std::string("; rebuild it with `cmake --build build --target ") + kImageModuleTarget +
           "`";
}

// Refuses a table from other sources: a stale module would be called with the wrong layout.
const DrImageModule& checked(const DrImageModule* table, const std::string& file) {
    if (!table)
        throw ModuleError("the image module " + file + " returned no table" + rebuild_hint());
    if (table->abi != DR_IMAGE_MODULE_ABI || table->size != sizeof(DrImageModule))
        throw ModuleError("the image module " + file + " is version " + std::to_string(table->abi) +
                          ", this deformray needs version " + std::to_string(DR_IMAGE_MODULE_ABI) +
                          rebuild_hint());
    return *table;
}

#ifdef DEFORMRAY_LINK_IMAGE_IO

const DrImageModule& load() {
    return checked(deformray_image_module(), "linked into deformray");
}

#else

std::vector<fs::path> candidates() {
    {
        std::lock_guard<std::mutex> lock(path_mutex());
        if (!chosen_path().empty()) return {chosen_path()};
    }
    std::error_code ec;
    const fs::path dir = fs::read_symlink("/proc/self/exe", ec).parent_path();
    if (ec) return {fs::path(kImageModuleFile)};
    return {dir / kImageModuleFile, dir / ".." / "lib" / "deformray" / kImageModuleFile};
}

// A line of dlerror's text (it names the file and the reason: a missing OpenImageIO, a file
// that is no shared object).
std::string dl_error() {
    const char* text = dlerror();
    return text ? text : "unknown error";
}

const DrImageModule& load() {
    const std::vector<fs::path> where = candidates();
    for (const fs::path& file : where) {
        std::error_code ec;
        if (!fs::exists(file, ec)) continue;
        void* handle = dlopen(file.c_str(), RTLD_NOW | RTLD_LOCAL);
        if (!handle)
            throw ModuleError("cannot load the image module: " + dl_error() + rebuild_hint());
        const auto entry =
            reinterpret_cast<DrImageModuleEntry>(dlsym(handle, DR_IMAGE_MODULE_ENTRY));
        if (!entry)
            throw ModuleError("the image module " + file.string() + " has no entry point " +
                              DR_IMAGE_MODULE_ENTRY + rebuild_hint());
        return checked(entry(), file.string());
    }
    std::string looked;
    for (const fs::path& file : where)
        looked += (looked.empty() ? "" : " or ") + file.lexically_normal().string();
    throw ModuleError("the image module is missing (looked for " + looked +
                      "); images cannot be read or written" + rebuild_hint());
}

#endif

}  // namespace

const DrImageModule& image_module() {
    // A failed load throws out of the initialiser, so the next call tries again.
    static const DrImageModule& table = load();
    return table;
}

void set_image_module_path(const std::string& path) {
    std::lock_guard<std::mutex> lock(path_mutex());
    chosen_path() = path;
}

}  // namespace dr
