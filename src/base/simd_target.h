#pragma once
// The attribute that compiles one function for AVX2 in a baseline (SSE2) build. Which of the two
// paths runs is chosen at run time (bvh/simd_isa.h).
//
// AVX2 without FMA: a fused multiply-add rounds once where the scalar code rounds twice, which
// would change box and triangle decisions against the binary tree and brute force. popcnt comes
// with every AVX2 CPU.
//
// Call such functions from code of the same target, or from always-inlined code that ends up
// inside it: GCC inlines a function only into one whose target includes the callee's, so an
// AVX2 function stays an out-of-line call (with every vector register spilled around it) when
// called from baseline code that is not itself inlined into AVX2 code.
#define DR_TARGET_AVX2 __attribute__((target("avx2,popcnt")))
// The same for AVX-512 (F, VL, DQ and BW: 16-lane vectors, and comparisons into mask
// registers), again without FMA: -ffp-contract=off keeps products and sums apart.
#define DR_TARGET_AVX512 __attribute__((target("avx512f,avx512vl,avx512dq,avx512bw,popcnt")))
