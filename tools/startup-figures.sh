#!/usr/bin/env bash
# Start-up figures (docs/performance.md, "Start-up"): wall time and peak RSS, median of 10 runs,
# of commands that touch no image, for a binary with image I/O linked in (BEFORE, built with
# -DDEFORMRAY_LINK_IMAGE_IO=ON) and one that loads the image module when first needed (AFTER);
# the shared libraries each maps; the start-up of an empty program linked against each heavy
# dependency alone; and a render of the default sequence by both, compared byte for byte.
#   tools/startup-figures.sh BEFORE AFTER [RUNS [RENDERS]]
#   e.g. tools/startup-figures.sh /tmp/build-linked/deformray build/deformray
set -euo pipefail
cd "$(dirname "$0")/.."
before="$(realpath "$1")" after="$(realpath "$2")" runs="${3:-10}" renders="${4:-3}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
mesh=assets/meshes/cow.off

# Prints "<median wall s> <median peak RSS MB>" of `runs` runs of the command.
median_run() {
  local walls=() rss=()
  for _ in $(seq "$runs"); do
    read -r w m < <(/usr/bin/time -f "%e %M" "$@" 2>&1 >/dev/null | tail -1)
    walls+=("$w") rss+=("$m")
  done
  local mw mr
  mw="$(printf '%s\n' "${walls[@]}" | sort -g | awk '{a[NR]=$1} END {print (a[int((NR+1)/2)]+a[int(NR/2)+1])/2}')"
  mr="$(printf '%s\n' "${rss[@]}" | sort -g | awk '{a[NR]=$1} END {print (a[int((NR+1)/2)]+a[int(NR/2)+1])/2/1024}')"
  printf '%.3f %.1f' "$mw" "$mr"
}

"$after" rays "$mesh" -n 1000 -o "$work/cow.rays" >/dev/null
echo "# deformray start-up: median of $runs runs (wall s, peak RSS MB); $(nproc) cores"
echo "# before: $before (image I/O linked in)"
echo "# after:  $after (image module loaded when first needed)"
printf '%-34s %8s %8s   %8s %8s\n' command "before s" "MB" "after s" "MB"
row() {
  local name="$1"; shift
  read -r bw bm < <(median_run "$before" "$@"; echo)
  read -r aw am < <(median_run "$after" "$@"; echo)
  printf '%-34s %8s %8s   %8s %8s\n' "$name" "$bw" "$bm" "$aw" "$am"
}
row "--help" --help
row "raycast cow.off, 1000 rays" raycast "$mesh" --rays "$work/cow.rays" -q
row "info cow.off" info "$mesh"
echo
echo "shared libraries mapped at start (ldd | wc -l): before $(ldd "$before" | wc -l), after $(ldd "$after" | wc -l)"
module="$(dirname "$after")/deformray_image_io.so"
if [[ -f "$module" ]]; then
  echo "the image module and what it maps when loaded: $(ldd "$module" | wc -l)"
fi

echo
echo "# an empty program linked against one dependency alone (median of $runs runs)"
printf '%-20s %8s %8s %6s\n' library "wall s" "MB" libs
echo 'int main() { return 0; }' >"$work/empty.cpp"
dep() {
  local name="$1"; shift
  g++ -o "$work/empty-$name" "$work/empty.cpp" -Wl,--no-as-needed "$@"
  read -r w m < <(median_run "$work/empty-$name"; echo)
  printf '%-20s %8s %8s %6s\n' "$name" "$w" "$m" "$(ldd "$work/empty-$name" | wc -l)"
}
dep none
dep OpenImageIO $(pkg-config --libs OpenImageIO)
dep Assimp $(pkg-config --libs assimp)
dep OpenMeshCore -lOpenMeshCore
dep oneTBB -ltbb
dep toml++ $(pkg-config --libs tomlplusplus)
dep zlib -lz

echo
echo "# the default sequence (sequences/default.toml), rendered by each binary"
render() {
  local bin="$1" out="$2" start end
  mkdir -p "$out"
  start="$(date +%s.%N)"
  "$bin" render sequences/default.toml -o "$out/f.####.png" -q
  end="$(date +%s.%N)"
  echo "$end - $start" | bc
}
for i in $(seq "$renders"); do
  echo "run $i: before $(render "$before" "$work/before-$i") s, after $(render "$after" "$work/after-$i") s"
done
frames="$(ls "$work/before-1" | wc -l)" differ=0
for f in "$work/before-1"/*; do
  cmp -s "$f" "$work/after-1/$(basename "$f")" || differ=$((differ + 1))
done
echo "frames: $frames, differing bytes in $differ of them (cmp)"
