#!/usr/bin/env bash
# Builds a checked (sanitized) variant of the tree with clang, without the benchmark:
#   tools/checked-build.sh asan   build-asan/: AddressSanitizer + UndefinedBehaviorSanitizer, and
#                                 the libFuzzer targets (tests/fuzz), which use the same sanitizers
#   tools/checked-build.sh tsan   build-tsan/: ThreadSanitizer, linked against a oneTBB built with
#                                 it (tools/onetbb-tsan.sh)
# Used by tools/ci-sanitizers.sh and tools/ci-fuzz.sh; rerunning only rebuilds what changed.
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in
  asan) sanitize=address,undefined; extra=(-DDEFORMRAY_FUZZ=ON) ;;
  tsan)
    sanitize=thread
    tools/onetbb-tsan.sh  # a oneTBB TSan can see into, under build-tsan/onetbb/
    extra=(-DTBB_DIR="$PWD/build-tsan/onetbb/install/lib/cmake/TBB")
    ;;
  *) echo "usage: tools/checked-build.sh asan|tsan" >&2; exit 2 ;;
esac
dir="build-$1"
cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
  -DDEFORMRAY_SANITIZE="$sanitize" -DDEFORMRAY_BENCHMARK=OFF "${extra[@]}" >/dev/null
cmake --build "$dir" -j"$(nproc)"
