// The kernels table of AVX2 (trace/kernels.h), compiled with that instruction set's flags.
#include "trace/kernel/entry_points.h"
#include "trace/kernel/isa_avx2.h"

namespace dr {

const TraceKernels kAvx2Kernels = kernel::kernels_of<kernel::Avx2>();

}  // namespace dr
