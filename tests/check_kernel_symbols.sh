#!/usr/bin/env bash
# Fails unless every kernels_*.o among the objects given defines exactly one external symbol, its
# TraceKernels table (trace/kernels.h), and every kernel_probes_*.o its KernelProbes table: see
# the test's comment in tests/CMakeLists.txt.
set -euo pipefail
checked=0
for object in "$@"; do
  case "$(basename "$object")" in
    kernels_*.o) table='dr::k(Sse2|Avx2|Avx512)Kernels' ;;
    kernel_probes_*.o) table='drtest::k(Sse2|Avx2|Avx512)Probes' ;;
    *) continue ;;
  esac
  checked=$((checked + 1))
  # Global symbols only (upper-case type), as nm prints them demangled.
  external=$(nm -C --defined-only "$object" | awk '$2 ~ /^[A-Z]$/ { $1 = ""; print }')
  if [ "$(printf '%s\n' "$external" | grep -c .)" -ne 1 ] ||
     ! printf '%s\n' "$external" | grep -Eq "^ [DR] $table\$"; then
    echo "$(basename "$object") defines other external symbols than its table:" >&2
    printf '%s\n' "$external" >&2
    exit 1
  fi
done
[ "$checked" -eq 6 ] || { echo "expected 6 kernel and probe objects, got $checked" >&2; exit 1; }
echo "kernel and probe objects: $checked, each exporting only its table"
