#pragma once
// Splitting `count` consecutive items into `n` contiguous chunks, the way a render farm hands a
// sequence's frames to the tasks of a job array: chunk k covers offsets [k*count/n,
// (k+1)*count/n), so chunk sizes differ by at most one, every item lands in exactly one chunk, and
// a chunk's bounds need nothing but (count, k, n): each task computes its own.
#include <cstdint>

namespace dr {

struct ChunkBounds {
    int begin, end;  // offsets into the items, end exclusive
};

// Requires 0 <= k < n and count >= 0; every chunk is non-empty when n <= count.
inline ChunkBounds chunk_bounds(int count, int k, int n) {
    const auto at = [&](int i) { return int(int64_t(i) * count / n); };
    return {at(k), at(k + 1)};
}

}  // namespace dr
