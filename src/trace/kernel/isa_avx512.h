#pragma once
// Kernel-private: the traits (entry_points.h) of the kernels in AVX-512 (F, VL, DQ, BW; compiled
// without FMA contraction, as every kernel is): AVX2's node test and packet walks, with leaves
// tested two packets (16 triangles) at a time and any hit's stack pushed by one compressed store.
#include "trace/kernel/lanes_avx512.h"
#include "trace/kernel/packet_walk.h"

#include "trace/kernels.h"

namespace dr::kernel {
namespace {

struct Avx512 : PacketWalks<Avx512Lanes> {
    static constexpr SimdIsa kIsa = SimdIsa::avx512;
    using Box = AvxLanes;
    using Tri = Avx512Lanes;

    // Stores the slots of `rest` as any hit's stack entries (SlotRef: first, then the count
    // marked kEntersAhead where `ahead`), lowest slot first, as push_rest's loop pushes them;
    // returns how many. It writes eight entries at `out`, those past the count being zero.
    static int push(const WideNode& n, int rest, int ahead, SlotRef* out) {
        const __m256i first = _mm256_load_si256(reinterpret_cast<const __m256i*>(n.first));
        const __m256i count = _mm256_load_si256(reinterpret_cast<const __m256i*>(n.count));
        const __mmask8 leaf = _mm256_test_epi32_mask(count, count);
        const __m256i flagged = _mm256_mask_or_epi32(count, leaf & __mmask8(ahead), count,
                                                     _mm256_set1_epi32(int(kEntersAhead)));
        // Interleaved: first[0], flagged[0], first[1], ... (index 16 + k is flagged[k]). The
        // upper halves of the casts are undefined, and never read.
        const __m512i pairs =
            _mm512_set_epi32(23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
        const __m512i refs = _mm512_permutex2var_epi32(_mm512_castsi256_si512(first), pairs,
                                                       _mm512_castsi256_si512(flagged));
        _mm512_storeu_si512(out, _mm512_maskz_compress_epi64(__mmask8(rest), refs));
        return _mm_popcnt_u32(unsigned(rest));
    }
};

}  // namespace
}  // namespace dr::kernel
