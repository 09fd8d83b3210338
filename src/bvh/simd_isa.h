#pragma once
// The SIMD instruction set that traversal runs with, chosen at run time. The baseline build is
// SSE2 (every x86-64 CPU); the wide walk also exists compiled for AVX2 and for AVX-512 (F, VL,
// DQ, BW), and this picks the best the CPU has, so one binary runs everywhere. All paths make the
// same IEEE operations in the same order, so they return the same hits bit for bit (tests run
// every one the CPU has).
#include <atomic>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "base/simd_target.h"

namespace dr {

enum class SimdIsa : unsigned char { sse2, avx2, avx512 };
inline constexpr SimdIsa kSimdIsas[] = {SimdIsa::sse2, SimdIsa::avx2, SimdIsa::avx512};

// The best this CPU runs.
SimdIsa best_simd_isa();
bool cpu_supports(SimdIsa isa);
const char* to_string(SimdIsa isa);
// "sse2", "avx2", "avx512" or "auto" (the best this CPU runs); nullopt for anything else.
std::optional<SimdIsa> parse_simd_isa(std::string_view name);
// Every name parse_simd_isa takes, "auto" first: the choices of a --simd flag.
std::vector<std::string> simd_isa_names();

namespace detail {
extern std::atomic<SimdIsa> g_trace_isa;
}

// Read on every ray: a relaxed load, no more.
inline SimdIsa trace_isa() {
    return detail::g_trace_isa.load(std::memory_order_relaxed);
}
// Throws std::invalid_argument if this CPU cannot run `isa`.
void set_trace_isa(SimdIsa isa);

}  // namespace dr
