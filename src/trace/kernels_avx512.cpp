// The kernels table of AVX-512 (trace/kernels.h), compiled with that instruction set's flags.
#include "trace/kernel/entry_points.h"
#include "trace/kernel/isa_avx512.h"

namespace dr {

const TraceKernels kAvx512Kernels = kernel::kernels_of<kernel::Avx512>();

}  // namespace dr
