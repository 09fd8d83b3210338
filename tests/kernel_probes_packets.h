#pragma once
// The frustum probe, for the instruction sets that walk packets of rays (packet_walk.h).
#include "kernel_probes_impl.h"
#include "trace/kernel/packet_walk.h"

namespace drtest {
namespace {

bool frustum_slots(const MeshTraceTree& tree, const Ray* rays, const WideNode& node, int* slots) {
    PacketSetup setup;
    PacketRays packet;
    const auto tmax_of = [rays](int i) { return rays[i].tmax; };
    if (!set_up_boxes(tree, rays, kRaysPerPacket, tmax_of, setup, packet)) return false;
    float tmax_hi = 0;
    for (int i = 0; i < kRaysPerPacket; ++i) tmax_hi = std::max(tmax_hi, rays[i].tmax);
    *slots = dr::kernel::frustum_slots(node, packet, tmax_hi);
    return true;
}

}  // namespace
}  // namespace drtest
