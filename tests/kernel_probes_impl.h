#pragma once
// The probes of kernel_probes.h over an instruction set's traits (trace/kernel/isa_*.h); included
// only by kernel_probes_*.cpp.
#include <algorithm>
#include <limits>

#include "kernel_probes.h"
#include "trace/kernel/triangle_filter.h"
#include "trace/kernel/walk.h"

namespace drtest {
namespace {

using namespace dr;
using namespace dr::kernel;

template <class Isa>
int node_slots(const WideNode& node, const Ray& ray, int* ahead) {
    const BoxRay br(ray);
    const NodeRay<typename Isa::Box> r(br);
    return test_node<typename Isa::Box, false>(node, r, ray.tmax, nullptr, ahead);
}

template <class Isa>
int any_hit_leaves(const MeshTraceTree& tree, const Ray& ray, LeafVisit* out, int max) {
    const BoxRay br(ray);
    float root_entry;
    TraceCounters counters;
    if (!enter_root(tree, br, ray.tmax, root_entry, counters)) return 0;
    int k = 0;
    auto record = [&](uint32_t first, uint32_t marked) {
        if (k < max) out[k] = {first, marked & ~kEntersAhead, bool(marked & kEntersAhead)};
        ++k;
        return false;
    };
    walk_any<Isa>(tree, br, ray.tmax, record, counters, SlotRef{0, 0});
    return k;
}

template <class Isa>
int kept_lanes(const TrianglePacket* packets, uint32_t count, const ShearedRay& sr, bool behind) {
    using Tri = typename Isa::Tri;
    const PacketRay<Tri> pr(sr);
    int kept = 0;
    for (uint32_t k = 0; k < count; k += Tri::kLanes) {
        const auto rows = Tri::rows(packets + k / kPacketLanes, int(k % kPacketLanes), count - k);
        const int valid = valid_lanes(k, count, Tri::kLanes);
        const int m = behind ? candidate_lanes<PacketFilter::line_and_behind, Tri>(rows, pr, valid)
                             : candidate_lanes<PacketFilter::line, Tri>(rows, pr, valid);
        kept |= m << k;
    }
    return kept;
}

template <class Isa>
constexpr KernelProbes probes_of(bool (*frustum)(const MeshTraceTree&, const Ray*, const WideNode&,
                                                 int*)) {
    return {Isa::kIsa, &node_slots<Isa>, &any_hit_leaves<Isa>, &kept_lanes<Isa>, frustum};
}

}  // namespace
}  // namespace drtest
