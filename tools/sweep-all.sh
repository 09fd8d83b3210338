#!/usr/bin/env bash
# Sweeps every shipped sequence over the fixed policies and auto, and prints how auto's total time
# compares with the best fixed policy's (the goal: within 5%) and with the ideal bound, rebuild
# quality at refit cost (the goal: within 10%). Arguments go to every sweep, e.g.
#   tools/sweep-all.sh --resolution 160x120 --repeat 3
# SWEEP_FRAMES (default 48) sets how many frames from 0 each sweep renders; SWEEP_SEQUENCES (default
# sequences/*.toml) which sequence files it sweeps.
set -euo pipefail
cd "$(dirname "$0")/.."
policies=refit,rebuild,every:5,every:20,volume:1.5,sah:1.3,rotate,partial:1.5,every:2@lbvh,temporal:8,auto
out=${SWEEP_OUT:-out/sweeps}
mkdir -p "$out"
printf "%-16s %-14s %10s %10s %10s %10s %11s\n" sequence best "best s" "auto s" "ideal s" \
  "auto/best" "auto/ideal"
for seq in ${SWEEP_SEQUENCES:-sequences/*.toml}; do
  name=$(basename "$seq" .toml)
  frames=0:$((${SWEEP_FRAMES:-48} - 1))
  case $name in large | *-1m) [ "${SWEEP_FRAMES:-48}" -gt 24 ] && frames=0:23 ;; esac
  build/deformray sweep "$seq" --policies "$policies" --frames "$frames" -q \
    --json "$out/$name.json" "$@" > "$out/$name.txt"
  # Columns: policy rebuilds build refit render total ...; the fixed policies are all but auto
  # and the ideal row, a bound rather than a policy.
  awk -v name="$name" '
    $1 == "auto" { auto = $6 }
    $1 == "ideal" { ideal = $6 }
    $1 != "auto" && $1 != "ideal" && $1 != "policy" && $1 !~ /^\(/ && (best == "" || $6 < best) { best = $6; which = $1 }
    END { printf "%-16s %-14s %10.3f %10.3f %10.3f %10.3f %11.3f\n", name, which, best, auto, ideal, auto / best, auto / ideal }
  ' "$out/$name.txt"
done
