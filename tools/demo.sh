#!/usr/bin/env bash
# The main job until the renderer lands: trace rays at a real scanned mesh and print hits and timings.
set -euo pipefail
cd "$(dirname "$0")/.."
mesh=assets/meshes/armadillo.off
mkdir -p out
build/deformray info "$mesh"
build/deformray rays "$mesh" -n 200000 -o out/armadillo.rays
build/deformray raycast "$mesh" --rays out/armadillo.rays > out/armadillo.hits
echo "first hits (triangle id, distance):"
head -n 5 out/armadillo.hits
echo "misses: $(grep -c '^-1' out/armadillo.hits || true) of $(wc -l < out/armadillo.hits)"
