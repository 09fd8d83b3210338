#!/usr/bin/env bash
# The BART benchmark scenes (kitchen, robots) under each rebuild policy at 512x512: per policy
# the tree rebuilds (every mesh tree's and the top tree's, the first builds included) and the
# build, refit, render and total time per frame, from `deformray sweep`.
#   tools/bench bart [--frames N] [--policies LIST] [--clock wall|cpu] [BART_DIR]
# BART_DIR (or DR_BART_DIR) holds kitchen/kitchen.aff and robots/Robot.aff; default ../shared/bart
# when it exists. N frames (default 60) from a stretch where things move: kitchen from frame 200
# (the car drives under the stools), robots from frame 400. DR_BUILD_DIR picks the build.
set -euo pipefail
cd "$(dirname "$0")/.."
frames=60
policies=refit,rebuild,every:10,volume:1.5,auto
clock=cpu
dir=${DR_BART_DIR:-}
while [[ $# -gt 0 ]]; do
  case "$1" in
    --frames) frames=$2; shift 2 ;;
    --policies) policies=$2; shift 2 ;;
    --clock) clock=$2; shift 2 ;;
    -h|--help) sed -n '2,8p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) echo "bench bart: unknown option $1" >&2; exit 2 ;;
    *) dir=$1; shift ;;
  esac
done
if [[ -z "$dir" && -d ../shared/bart ]]; then dir=../shared/bart; fi
if [[ -z "$dir" || ! -f "$dir/kitchen/kitchen.aff" || ! -f "$dir/robots/Robot.aff" ]]; then
  echo "bench bart: give the directory holding kitchen/kitchen.aff and robots/Robot.aff" \
       "(BART's scenes; see docs/guide.md)" >&2
  exit 2
fi
if ! [[ "$frames" =~ ^[1-9][0-9]*$ ]]; then echo "bench bart: --frames needs a count" >&2; exit 2; fi
build=${DR_BUILD_DIR:-build}
cmake -S . -B "$build" >/dev/null
cmake --build "$build" --target deformray -j"$(nproc)" >/dev/null
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

echo "BART at 512x512, $frames frames per scene, $clock time, $(nproc) threads" \
     "($(git rev-parse --short HEAD 2>/dev/null || echo unknown))"
for scene in kitchen/kitchen.aff:200 robots/Robot.aff:400; do
  file=${scene%%:*}
  first=${scene##*:}
  last=$((first + frames - 1))
  echo
  echo "== $file, frames $first:$last"
  "$build/deformray" sweep "$dir/$file" --policies "$policies" --frames "$first:$last" \
    --resolution 512x512 --clock "$clock" --quiet --csv "$work/sweep.csv" 2>/dev/null
  echo
  echo "per frame (ms; \"w/ build\": frames in which some tree was rebuilt):"
  awk -F, 'NR > 1 {
      p = $1; if (!(p in n)) order[++k] = p
      n[p]++; b[p] += $4; r[p] += $5; x[p] += $6; builds[p] += ($3 == "build")
    }
    END {
      printf "%-12s %7s %9s %9s %9s %9s %9s\n", "policy", "frames", "w/ build", "build", "refit", "render", "total"
      for (i = 1; i <= k; ++i) { p = order[i]
        printf "%-12s %7d %9d %9.2f %9.2f %9.2f %9.2f\n", p, n[p], builds[p], b[p] / n[p],
               r[p] / n[p], x[p] / n[p], (b[p] + r[p] + x[p]) / n[p] }
    }' "$work/sweep.frames.csv"
done
