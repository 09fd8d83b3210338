#pragma once
// The linear builder behind SplitStrategy::lbvh (build.h): primitives sorted by the Morton codes
// of their centroids, every node split where its range's codes first differ. build_bvh dispatches
// here; nothing else should call it.
#include <span>

#include "bvh/build.h"

namespace dr {

// prim_boxes is non-empty and options are checked. Same contract as build_bvh.
void build_lbvh(std::span<const Aabb> prim_boxes, const BuildOptions& options,
                BuildWorkspace& workspace, Bvh& out);

}  // namespace dr
