#pragma once
#include <cstdint>

namespace dr {

// A 32-bit integer hash with good avalanche (Chris Wellons' lowbias32): seeds per pixel, sample
// and triangle without any generator state, so results never depend on evaluation order.
inline uint32_t hash32(uint32_t x) {
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

// A float in [0, 1) from the top 24 bits of a hash.
inline float hash_unit(uint32_t h) {
    return float(h >> 8) * 0x1p-24f;
}

}  // namespace dr
