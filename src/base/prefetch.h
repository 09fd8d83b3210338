#pragma once
// Asking for memory ahead of its use, for walks and sweeps that wait on memory more than on
// arithmetic.
#include <cstddef>

namespace dr {

// Asks for every cache line of *p, to be read. Always inlined, as every helper that only
// prefetches must be: GCC finds such a function free of side effects and drops the calls it does
// not inline.
template <class T>
[[gnu::always_inline]] inline void prefetch_lines(const T* p) {
    for (size_t line = 0; line < sizeof(T); line += 64)
        __builtin_prefetch(reinterpret_cast<const char*>(p) + line, 0, 3);
}

}  // namespace dr
