#include "kernel_probes_impl.h"
#include "trace/kernel/isa_sse2.h"

namespace drtest {

const KernelProbes kSse2Probes = probes_of<dr::kernel::Sse2>(nullptr);

}  // namespace drtest
