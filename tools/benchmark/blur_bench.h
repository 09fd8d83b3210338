#pragma once
// `deformray-bench embree --blur`: deformray's tree over time against Embree's motion blur on the
// comparison's workloads (blur_bench.cpp, docs/performance.md's Motion blur).
#include <string>
#include <vector>

#include "embree_bench.h"

namespace dr::bench {

// embree_isa: Embree's instruction set, empty for its best.
int run_blur_bench(const EmbreeArgs& a, const std::string& embree_isa,
                   const std::vector<std::string>& workloads);

}  // namespace dr::bench
