// The kernels table of SSE2 (trace/kernels.h), compiled with that instruction set's flags.
#include "trace/kernel/entry_points.h"
#include "trace/kernel/isa_sse2.h"

namespace dr {

const TraceKernels kSse2Kernels = kernel::kernels_of<kernel::Sse2>();

}  // namespace dr
