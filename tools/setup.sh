#!/usr/bin/env bash
# Installs every dependency from Debian packages, fetches the real meshes into assets/, and builds
# a Release build in build/. Idempotent; safe to rerun. Runs as root or through sudo.
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(
  build-essential cmake pkg-config
  libglm-dev libopenmesh-dev libopenimageio-dev libtbb-dev libcli11-dev libtomlplusplus-dev
  catch2 libassimp-dev libembree-dev zlib1g-dev
  libcgal-demo assimp-testmodels python3-matplotlib
  slurm-wlm munge
  clang libclang-rt-14-dev
  ffmpeg
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  echo "setup: installing ${missing[*]}"
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
    "${missing[@]}" >/dev/null
fi

tools/get-meshes.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build -j"$(nproc)"
tools/bake-assets.sh
echo "setup: built build/deformray"
