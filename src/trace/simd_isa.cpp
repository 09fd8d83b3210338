#include "trace/simd_isa.h"

#include "trace/kernels.h"

#include <stdexcept>
#include <string>

namespace dr {

bool cpu_supports(SimdIsa isa) {
    switch (isa) {
        case SimdIsa::sse2:
            return true;
        case SimdIsa::avx2:
            return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("popcnt");
        case SimdIsa::avx512:
            return cpu_supports(SimdIsa::avx2) && __builtin_cpu_supports("avx512f") &&
                   __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512dq") &&
                   __builtin_cpu_supports("avx512bw");
    }
    return false;
}

SimdIsa best_simd_isa() {
    if (cpu_supports(SimdIsa::avx512)) return SimdIsa::avx512;
    return cpu_supports(SimdIsa::avx2) ? SimdIsa::avx2 : SimdIsa::sse2;
}

const char* to_string(SimdIsa isa) {
    switch (isa) {
        case SimdIsa::sse2:
            return "sse2";
        case SimdIsa::avx2:
            return "avx2";
        case SimdIsa::avx512:
            return "avx512";
    }
    return "?";
}

std::optional<SimdIsa> parse_simd_isa(std::string_view name) {
    if (name == "auto") return best_simd_isa();
    for (SimdIsa isa : kSimdIsas)
        if (name == to_string(isa)) return isa;
    return std::nullopt;
}

std::vector<std::string> simd_isa_names() {
    std::vector<std::string> names{"auto"};
    for (SimdIsa isa : kSimdIsas) names.emplace_back(to_string(isa));
    return names;
}

namespace {

const TraceKernels* kernels_of(SimdIsa isa) {
    switch (isa) {
        case SimdIsa::sse2:
            return &kSse2Kernels;
        case SimdIsa::avx2:
            return &kAvx2Kernels;
        case SimdIsa::avx512:
            return &kAvx512Kernels;
    }
    return &kSse2Kernels;
}

}  // namespace

namespace detail {
std::atomic<const TraceKernels*> g_kernels{kernels_of(best_simd_isa())};
}

SimdIsa trace_isa() {
    return kernels().isa;
}

void set_trace_isa(SimdIsa isa) {
    if (!cpu_supports(isa))
        throw std::invalid_argument(std::string("this CPU cannot run ") + to_string(isa));
    detail::g_kernels.store(kernels_of(isa), std::memory_order_relaxed);
}

}  // namespace dr
