#pragma once
// What the fuzz targets share: the loaders read paths, so each input is written to a file first
// (in /dev/shm when there is one: memory, not disk), and a loader may only return or throw
// InputError. Anything else (another exception, a crash, a sanitizer report) is a finding.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

namespace drfuzz {

// A file that holds one fuzz input; removed when the object goes away.
class InputFile {
  public:
    InputFile(const uint8_t* data, size_t size, const std::string& extension) {
        namespace fs = std::filesystem;
        const fs::path dir =
            fs::is_directory("/dev/shm") ? fs::path("/dev/shm") : fs::temp_directory_path();
        path_ = (dir / ("deformray-fuzz-" + std::to_string(::getpid()) + extension)).string();
        std::FILE* f = std::fopen(path_.c_str(), "wb");
        if (!f) std::abort();
        if (size > 0 && std::fwrite(data, 1, size, f) != size) std::abort();
        if (std::fclose(f) != 0) std::abort();
    }
    ~InputFile() { std::remove(path_.c_str()); }
    InputFile(const InputFile&) = delete;
    InputFile& operator=(const InputFile&) = delete;
    const std::string& path() const { return path_; }

  private:
    std::string path_;
};

}  // namespace drfuzz
