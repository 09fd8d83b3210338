#pragma once
// Big buffers that live across frames (a builder's workspace, a tree rebuilt every frame) are
// backed by 2 MB pages where the kernel allows it (transparent huge pages in "madvise" mode, as on
// Debian): one fault per 2 MB instead of 512, and fewer TLB misses. Measured on a 1M-triangle
// build: the 4 KB page faults of fresh buffers cost about as much as the build itself.
#include <sys/mman.h>

#include <cstddef>
#include <cstdint>
#include <vector>

namespace dr {

// Asks for huge pages on the 2 MB-aligned part of [data, data + bytes). Advice only: nothing
// changes where the kernel says no.
inline void advise_huge_pages(void* data, size_t bytes) {
    constexpr uintptr_t kHuge = uintptr_t(2) << 20;
    const uintptr_t begin = (reinterpret_cast<uintptr_t>(data) + kHuge - 1) & ~(kHuge - 1);
    const uintptr_t end = (reinterpret_cast<uintptr_t>(data) + bytes) & ~(kHuge - 1);
    if (end > begin) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
}

// v.resize(n), with huge pages advised on new storage before its first touch.
template <class T>
void resize_on_huge_pages(std::vector<T>& v, size_t n) {
    if (n > v.capacity()) {
        v.reserve(n);
        advise_huge_pages(v.data(), n * sizeof(T));
    }
    v.resize(n);
}

// v.resize(n) for a vector whose contents will all be written anew: storage too small is freed
// before the new is taken, so that the two are never held at once and nothing is copied.
template <class T>
void renew_on_huge_pages(std::vector<T>& v, size_t n) {
    if (n > v.capacity()) v = std::vector<T>();
    resize_on_huge_pages(v, n);
}

}  // namespace dr
