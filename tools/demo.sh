#!/usr/bin/env bash
# The main job: render the default sequence (two scanned dragons waving under a sun) to
# out/default/, with per-frame statistics in out/default.csv.
set -euo pipefail
cd "$(dirname "$0")/.."
build/deformray render sequences/default.toml --overwrite --stats out/default.csv "$@"
echo "demo: frames in out/default/, per-frame statistics in out/default.csv"
