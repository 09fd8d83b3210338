#include "kernel_probes_packets.h"
#include "trace/kernel/isa_avx2.h"

namespace drtest {

const KernelProbes kAvx2Probes = probes_of<dr::kernel::Avx2>(&frustum_slots);

}  // namespace drtest
