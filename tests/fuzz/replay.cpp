// Without libFuzzer: runs a fuzz target once on every file under the directories (or files) given,
// so the seed corpus and every crash ever found are replayed by ctest with the normal compiler.
// Exits non-zero when a path is missing or holds no input; a finding itself crashes or aborts.
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);

namespace {

void replay(const std::filesystem::path& file) {
    std::ifstream in(file, std::ios::binary);
    const std::vector<uint8_t> bytes{std::istreambuf_iterator<char>(in), {}};
    LLVMFuzzerTestOneInput(bytes.data(), bytes.size());
}

}  // namespace

int main(int argc, char** argv) {
    namespace fs = std::filesystem;
    size_t count = 0;
    for (int i = 1; i < argc; ++i) {
        const fs::path root(argv[i]);
        if (!fs::exists(root)) {
            std::fprintf(stderr, "%s: no such file or directory\n", argv[i]);
            return 2;
        }
        if (!fs::is_directory(root)) {
            replay(root), ++count;
            continue;
        }
        for (const auto& entry : fs::recursive_directory_iterator(root))
            if (entry.is_regular_file()) replay(entry.path()), ++count;
    }
    std::printf("replayed %zu inputs\n", count);
    return count > 0 ? 0 : 2;
}
