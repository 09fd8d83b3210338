#pragma once
// What a closest-hit trace gives: the hit, keyed for ties by (instance, triangle), and where its
// triangle lies in the trace tree, for its normal once the walk is done.
#include <cstdint>
#include <limits>

#include "geom/ray.h"
#include "trace/triangle_packet.h"

namespace dr {

// A hit in a scene of instances; a lone mesh's hits are those of instance 0.
struct SceneHit {
    float t = std::numeric_limits<float>::infinity();
    uint32_t inst = kNoHit;
    uint32_t prim = kNoHit;
    float u = 0, v = 0;
    bool found() const { return prim != kNoHit; }
};

// Ties at equal t go to the lower (instance, primitive): images never depend on tree shape.
inline bool closer(float t, uint32_t inst, uint32_t prim, const SceneHit& best) {
    return t < best.t ||
           (t == best.t && (inst < best.inst || (inst == best.inst && prim < best.prim)));
}

// The hit triangle's lane; set with the hit, read only if there is one (left uninitialised:
// packets of rays keep eight of these).
struct HitLane {
    const TrianglePacket* packet;
    int lane;
};

}  // namespace dr
