#!/usr/bin/env bash
# CI: the whole test suite under AddressSanitizer + UndefinedBehaviorSanitizer (build-asan/). The
# first report stops its test with a failure, so a green run means zero findings.
#
# With DEFORMRAY_TSAN=1, also the parallel build, refit and render tests under ThreadSanitizer
# (build-tsan/). Not on by default: Debian's libtbb.so is not built with -fsanitize=thread, so
# TSan cannot see the ordering its scheduler provides and reports every parallel_for result the
# caller reads afterwards (measured: 561 reports over these tests, all with oneTBB's task
# hand-off on one side). Zero findings needs oneTBB built from source with TSan.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs="$(nproc)"

tools/checked-build.sh asan
ASAN_OPTIONS=halt_on_error=1:detect_leaks=1:abort_on_error=1 \
UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
  ctest --test-dir build-asan --output-on-failure -j"$jobs"

if [ "${DEFORMRAY_TSAN:-0}" = 1 ]; then
  tools/checked-build.sh tsan
  TSAN_OPTIONS="halt_on_error=1:second_deadlock_stack=1:suppressions=$PWD/tools/tsan.supp" \
    build-tsan/tests/deformray_tests "[build],[refit],[render]"
fi
echo "ci-sanitizers: no findings"
