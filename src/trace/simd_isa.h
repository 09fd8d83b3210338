#pragma once
// The SIMD instruction set that traversal runs with, chosen once at start-up (the best the CPU
// has) or by --simd. The baseline build is SSE2 (every x86-64 CPU); the kernels are also compiled
// for AVX2 and for AVX-512 (F, VL, DQ, BW), each in its own translation unit (trace/kernels.h), so
// one binary runs everywhere. All of them make the same IEEE operations in the same order, so
// they return the same hits bit for bit (tests run every one the CPU has).
#include <optional>
#include <string>
#include <string_view>
#include <vector>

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

// The instruction set of the kernels in use.
SimdIsa trace_isa();
// Chooses the kernels of `isa` for every later trace. Throws std::invalid_argument if this CPU
// cannot run `isa`.
void set_trace_isa(SimdIsa isa);

}  // namespace dr
