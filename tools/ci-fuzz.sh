#!/usr/bin/env bash
# CI: a bounded libFuzzer run of each target (FUZZ_SECONDS each, default 60) on the
# AddressSanitizer + UndefinedBehaviorSanitizer build, starting from the seed corpus in
# tests/fuzz/corpus/. A crash, a sanitizer report, a timeout or running out of memory fails the
# run and leaves the input in build-asan/fuzz-findings/: fix the bug, then keep the input under
# tests/fuzz/regressions/<target>/, where ctest replays it forever.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${FUZZ_SECONDS:-60}"

tools/checked-build.sh asan
mkdir -p build-asan/fuzz-findings
for target in sequence rays mesh aff; do
  work="build-asan/fuzz-corpus/$target"  # new inputs go here; the seeds stay as committed
  mkdir -p "$work"
  echo "ci-fuzz: $target for $seconds s"
  build-asan/tests/fuzz/fuzz_"$target" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
    -print_final_stats=1 -artifact_prefix="build-asan/fuzz-findings/$target-" \
    "$work" "tests/fuzz/corpus/$target" 2>&1 | grep -v '^#[0-9]' || {
    echo "ci-fuzz: $target found a problem; see build-asan/fuzz-findings/" >&2
    exit 1
  }
done
echo "ci-fuzz: no findings"
