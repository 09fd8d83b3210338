#!/usr/bin/env bash
# Builds oneTBB's libtbb with ThreadSanitizer from Debian's own source package (the version
# installed, so the ABI is the one every other library was built against) and installs it under
# build-tsan/onetbb/: TSan must see oneTBB's synchronisation to know that what a parallel_for
# wrote is ordered before the caller reads it, and Debian's libtbb.so is not instrumented.
# Only libtbb: no tests, no tbbmalloc (the project does not link it), no hwloc binding.
# Idempotent: does nothing when that version is installed there already. Needs root or sudo for
# a deb-src entry and dpkg-dev when they are missing.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$PWD/build-tsan/onetbb"
version="$(dpkg-query -W -f='${source:Version}' libtbb-dev)"
if [ -f "$root/install/lib/cmake/TBB/TBBConfig.cmake" ] && [ "$(cat "$root/version" 2>/dev/null)" = "$version" ]; then
  exit 0
fi
sudo=""
[ "$(id -u)" -eq 0 ] || sudo="sudo"
apt_quiet=(env DEBIAN_FRONTEND=noninteractive apt-get -qq)
if ! dpkg-query -W -f='${Status}' dpkg-dev 2>/dev/null | grep -q "install ok installed"; then
  $sudo "${apt_quiet[@]}" update
  $sudo "${apt_quiet[@]}" install -y --no-install-recommends dpkg-dev >/dev/null
fi
if ! apt-cache showsrc onetbb 2>/dev/null | grep -q "^Version: $version\$"; then
  # Debian 12's default sources list binary packages only.
  $sudo tee /etc/apt/sources.list.d/deformray-deb-src.sources >/dev/null <<'SOURCES'
Types: deb-src
URIs: http://deb.debian.org/debian
Suites: bookworm bookworm-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SOURCES
  $sudo "${apt_quiet[@]}" update
fi
rm -rf "$root"
mkdir -p "$root"
echo "onetbb-tsan: building libtbb $version with -fsanitize=thread"
(cd "$root" && apt-get source "onetbb=$version" >source.log 2>&1) || {
  cat "$root/source.log" >&2
  echo "onetbb-tsan: apt-get source onetbb=$version failed" >&2
  exit 1
}
src="$(find "$root" -mindepth 1 -maxdepth 1 -type d -name 'onetbb-*' | head -n 1)"
cmake -S "$src" -B "$root/build" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_COMPILER=clang++ -DTBB_SANITIZE=thread -DTBB_TEST=OFF -DTBBMALLOC_BUILD=OFF \
  -DTBB_STRICT=OFF -DTBB_DISABLE_HWLOC_AUTOMATIC_SEARCH=ON -DCMAKE_INSTALL_PREFIX="$root/install" \
  >/dev/null
cmake --build "$root/build" -j"$(nproc)" >/dev/null
cmake --install "$root/build" >/dev/null
echo "$version" >"$root/version"
