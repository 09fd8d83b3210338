#include "kernel_probes_packets.h"
#include "trace/kernel/isa_avx512.h"

namespace drtest {

const KernelProbes kAvx512Probes = probes_of<dr::kernel::Avx512>(&frustum_slots);

}  // namespace drtest
