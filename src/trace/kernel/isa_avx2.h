#pragma once
// Kernel-private: the traits (entry_points.h) of the kernels in AVX2 (compiled with -mavx2
// -mpopcnt, no FMA: a fused multiply-add rounds once where the scalar tests round twice): all eight
// slots of a node and a whole triangle packet at a time, and packets of rays walked together, a ray
// per lane.
#include "trace/kernel/lanes_avx.h"
#include "trace/kernel/packet_walk.h"

#include "trace/kernels.h"

namespace dr::kernel {
namespace {

struct Avx2 : PacketWalks<AvxLanes> {
    static constexpr SimdIsa kIsa = SimdIsa::avx2;
    using Box = AvxLanes;
    using Tri = AvxLanes;
};

}  // namespace
}  // namespace dr::kernel
