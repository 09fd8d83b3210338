#!/usr/bin/env bash
# CI: the whole test suite under AddressSanitizer + UndefinedBehaviorSanitizer (build-asan/), then
# the parallel build, refit, render and tree-maintenance tests under ThreadSanitizer
# (build-tsan/, linked against a oneTBB built with TSan from Debian's source package, so that TSan
# sees the scheduler's synchronisation). The first report stops its test with a failure, so a green run means zero
# findings. The only suppressions are in tools/lsan.supp, each entry explained there; TSan needs
# none.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs="$(nproc)"

tools/checked-build.sh asan
ASAN_OPTIONS=halt_on_error=1:detect_leaks=1:abort_on_error=1 \
LSAN_OPTIONS="suppressions=$PWD/tools/lsan.supp:print_suppressions=0" \
UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
  ctest --test-dir build-asan --output-on-failure -j"$jobs"

tools/checked-build.sh tsan
TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1 \
  build-tsan/tests/deformray_tests "[build],[refit],[render],[lbvh],[rotate],[partial],[temporal]"
echo "ci-sanitizers: no findings"
