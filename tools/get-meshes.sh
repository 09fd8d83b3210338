#!/usr/bin/env bash
# Extracts real meshes from Debian packages into assets/ (gitignored; nothing third-party is
# committed): scanned meshes from libcgal-demo, animated characters from assimp-testmodels.
set -euo pipefail
cd "$(dirname "$0")/.."

cgal=/usr/share/doc/libcgal-dev/data.tar.gz
if [ ! -f "$cgal" ]; then
  echo "get-meshes: $cgal is missing; install it with: sudo apt-get install libcgal-demo" >&2
  exit 1
fi
meshes=(armadillo bunny00 ChineseDragon-10kv camel elephant cow elk bear homer knot)
mkdir -p assets/meshes
need=()
for m in "${meshes[@]}"; do
  [ -s "assets/meshes/$m.off" ] || need+=("data/meshes/$m.off")
done
if [ ${#need[@]} -gt 0 ]; then
  tmp=$(mktemp -d)
  trap 'rm -rf "$tmp"' EXIT
  tar -xzf "$cgal" -C "$tmp" "${need[@]}"
  for f in "${need[@]}"; do mv "$tmp/$f" "assets/meshes/$(basename "$f")"; done
fi

models=/usr/share/assimp/models
if [ -d "$models" ]; then
  mkdir -p assets/anim
  for f in MD2/faerie.md2 MD2/faerie2.bmp MD2/sydney.md2 MD2/sydney.bmp X/Testwuson.X; do
    [ -f "$models/$f" ] && cp -u "$models/$f" assets/anim/
  done
  morph=glTF2/glTF-Sample-Models/AnimatedMorphCube-glTF
  for f in AnimatedMorphCube.gltf AnimatedMorphCube.bin; do
    [ -f "$models/$morph/$f" ] && cp -u "$models/$morph/$f" assets/anim/
  done
fi
echo "get-meshes: $(ls assets/meshes | wc -l) meshes in assets/meshes"
