#!/usr/bin/env bash
# Bakes the derived assets that the mesh-sequence and morph sequences play, from the sources in
# sequences/sources/ and the extracted meshes, into assets/baked/ (gitignored). Needs build/.
set -euo pipefail
cd "$(dirname "$0")/.."
out=assets/baked
mkdir -p "$out"
bake() {  # bake SOURCE MESH PATTERN CHECK_FILE
  [ -s "$4" ] && return 0
  build/deformray bake "sequences/sources/$1.toml" --mesh "$2" -o "$3" --overwrite
}
bake cloth-coarse cloth "$out/cloth.####.obj" "$out/cloth.0023.obj"
bake cloth-fine cloth "$out/cloth.####.obj" "$out/cloth.0047.obj"
bake armadillo-twisted armadillo "$out/armadillo-twisted.obj" "$out/armadillo-twisted.obj"
bake armadillo-bent armadillo "$out/armadillo-bent.obj" "$out/armadillo-bent.obj"
# The shape-key scene is generated whole by its source, a glTF writer.
[ -s "$out/shapekeys.gltf" ] || python3 sequences/sources/shapekeys.py "$out/shapekeys.gltf"
echo "bake-assets: $(ls "$out" | wc -l) files in $out"
