#!/usr/bin/env bash
# A sequence rendered on a real Slurm cluster equals, bit for bit, the same sequence rendered by
# one process; a task killed mid-frame leaves no partial frame, and resubmitting only its chunk
# completes the sequence. Starts a throwaway single-node cluster (tests/slurm/local_cluster.sh),
# submits through tools/slurm/submit.sh, checks with `deformray verify`, stops its daemons by pid.
# Fails, never skips, when Slurm cannot run here.
#   test_slurm_array.sh DEFORMRAY_BIN SOURCE_DIR
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: test_slurm_array.sh DEFORMRAY_BIN SOURCE_DIR" >&2; exit 2; }
bin=$1 src=$2
submit=$src/tools/slurm/submit.sh
# shellcheck disable=SC1091  # sourced by path at run time
. "$src/tests/slurm/local_cluster.sh"

work=$(mktemp -d "${TMPDIR:-/tmp}/deformray-slurm.XXXXXX")
cleanup() {
  cluster_stop
  rm -rf "$work"
}
trap cleanup EXIT
trap 'exit 130' INT TERM  # a ctest timeout still stops the daemons
fail() {
  echo "test_slurm_array: FAIL: $*" >&2
  exit 1
}
step() { echo "test_slurm_array: $*"; }

cluster_start "$work/cluster" || fail "could not start a local Slurm cluster (see above)"
export DEFORMRAY_BIN=$bin
cd "$work"
mkdir logs

# Eight frames of procedural meshes (no assets): a waving, twisting icosphere over a ground box.
cat >anim.toml <<'TOML'
frames = { count = 8, fps = 12 }
output = { pattern = "unused/f.####.png", width = 64, height = 48, samples = 2 }
camera = { fov = 45, from = [0.3, 1.6, 3.2], at = [0, 0.4, 0] }
bvh = { builder = "sah", leaf_size = 2, policy = "refit" }
[[lights]]
type = "direct"
direction = [1, 2, 0.5]
[[meshes]]
name = "blob"
icosphere = { level = 3, radius = 0.5 }
color = [0.8, 0.5, 0.3]
deform = [{ type = "wave", amplitude = 0.12, wavelength = 0.4, speed = 1.5 },
          { type = "twist", rate = 2.5, frequency = 1 }]
[[instances]]
mesh = "blob"
translate = [0, 0.5, 0]
[[meshes]]
name = "ground"
box = [5, 0.1, 5]
TOML

# Waits until no task of job $1 is queued or running.
wait_gone() {
  local _
  for _ in $(seq 1 240); do
    [ -z "$(squeue -h -j "$1" 2>/dev/null)" ] && return 0
    sleep 0.5
  done
  fail "job $1 still in the queue after 120 s: $(squeue -j "$1" 2>&1)"
}

same_frames() { # same_frames DIR_A DIR_B FIRST LAST
  local f name
  for f in $(seq "$3" "$4"); do
    name=$(printf 'f.%04d.png' "$f")
    cmp "$1/$name" "$2/$name" || fail "$2/$name differs from the single-process $1/$name"
  done
}

step "one process renders the reference"
"$bin" render anim.toml -q -o ref/f.####.png

step "four array tasks render the same sequence"
"$submit" anim.toml 4 --wait -o "logs/%A_%a.log" -- -o farm/f.####.png >job.id ||
  fail "the array job failed: $(cat logs/* 2>/dev/null)"
"$bin" verify anim.toml --chunks 4 -o farm/f.####.png >verify.txt ||
  fail "verify after a complete run: $(cat verify.txt)"
[ "$(ls -A farm)" = "$(printf 'f.%04d.png\n' 0 1 2 3 4 5 6 7)" ] ||
  fail "expected frames 0 to 7 and nothing else in farm/, got: $(ls -A farm)"
same_frames ref farm 0 7
for k in 0 1 2 3; do
  grep -q "chunk $k/4 of anim.toml" logs/"$(cat job.id)_$k.log" || fail "no log line from task $k"
done

step "sbatch on render.sbatch alone takes N from SLURM_ARRAY_TASK_COUNT, and refuses a partial array"
sbatch_script=$src/tools/slurm/render.sbatch
(unset DEFORMRAY_CHUNKS; sbatch --wait --array=0-3 -o "logs/direct-%a.log" "$sbatch_script" anim.toml \
  -o direct/f.####.png >/dev/null) || fail "the plain sbatch array failed: $(cat logs/direct-*)"
same_frames ref direct 0 7
code=0
(unset DEFORMRAY_CHUNKS; sbatch --wait --array=1,3 -o "logs/partial-%a.log" "$sbatch_script" \
  anim.toml -o partial/f.####.png >/dev/null) || code=$?
[ "$code" -ne 0 ] || fail "a partial array without DEFORMRAY_CHUNKS ran"
grep -q "set DEFORMRAY_CHUNKS=N" logs/partial-1.log || fail "no clear refusal: $(cat logs/partial-*)"
[ ! -e partial ] || fail "a refused task wrote frames: $(ls -A partial)"

step "verify names the chunks of missing or cut-short frames; resubmitting them completes"
rm farm/f.0002.png
head -c 200 ref/f.0007.png >farm/f.0007.png
code=0
"$bin" verify anim.toml --chunks 4 -o farm/f.####.png >verify.txt || code=$?
[ "$code" -eq 5 ] || fail "verify with a frame missing exited $code, not 5: $(cat verify.txt)"
grep -qx "resubmit: --array=1,3" verify.txt || fail "verify named the wrong chunks: $(cat verify.txt)"
array=$(sed -n 's/^resubmit: //p' verify.txt)
"$submit" anim.toml 4 "$array" --wait -o "logs/%A_%a.log" -- -o farm/f.####.png >/dev/null ||
  fail "the resubmitted chunks failed: $(cat logs/* 2>/dev/null)"
"$bin" verify anim.toml --chunks 4 -o farm/f.####.png >verify.txt ||
  fail "verify after the resubmission: $(cat verify.txt)"
same_frames ref farm 0 7

# Chunk 2 (frames 4:5) again, at a size where a frame takes seconds, killed once frame 4 is out.
# The frame must outlast the kill's delivery under a loaded machine: with 128 samples a Release
# frame takes about 4.5 s (2 threads), and under ctest -j2 frame 5 sometimes finished first;
# 384 samples take about 15 s. DEFORMRAY_SLURM_SLOW_SAMPLES: fewer samples for a
# build whose frames are slow anyway (a sanitizer build, tests/CMakeLists.txt), so that the step
# stays seconds, not minutes.
slow=(--resolution 800x600 --samples "${DEFORMRAY_SLURM_SLOW_SAMPLES:-384}")
step "a task killed mid-frame leaves no partial frame"
"$bin" render anim.toml -q -o slowref/f.####.png --frames 4:5 "${slow[@]}"
job=$("$submit" anim.toml 4 --array=2 -o "logs/%A_%a.log" -- -o slow/f.####.png "${slow[@]}")
for _ in $(seq 1 1200); do
  [ -e slow/f.0004.png ] && break
  [ -n "$(squeue -h -j "$job")" ] || fail "chunk 2 ended before its first frame: $(cat logs/"$job"_2.log)"
  sleep 0.1
done
[ -e slow/f.0004.png ] || fail "chunk 2 wrote no frame in 120 s"
scancel --full --signal=KILL "${job}_2"
wait_gone "$job"
[ ! -e slow/f.0005.png ] || fail "frame 5 finished before the kill: the test needs a slower frame"
[ "$(ls -A slow)" = f.0004.png ] || fail "the kill left more than frame 4 in slow/: $(ls -A slow)"
inode=$(stat -c %i slow/f.0004.png)
# What a kill during the write leaves: the writer's temporary file, cut short, beside the frame.
head -c 300 slow/f.0004.png >slow/.f.0005.partial-99999.png
code=0
"$bin" verify anim.toml --chunks 4 -o slow/f.####.png --resolution 800x600 >verify.txt || code=$?
[ "$code" -eq 5 ] || fail "verify with frame 5 missing exited $code, not 5: $(cat verify.txt)"
grep -qx "chunk 2 (frames 4:5): 1 missing (5)" verify.txt ||
  fail "verify did not report frame 5 of chunk 2 missing: $(cat verify.txt)"
grep -q "1 temporary files of killed writers" verify.txt ||
  fail "verify did not report the temporary file: $(cat verify.txt)"

step "resubmitting only chunk 2 (render --resume) completes it, identically"
"$submit" anim.toml 4 --array=2 --wait -o "logs/%A_%a.log" -- -o slow/f.####.png "${slow[@]}" \
  >/dev/null || fail "the resubmitted chunk failed: $(cat logs/* 2>/dev/null)"
same_frames slowref slow 4 5
[ "$(stat -c %i slow/f.0004.png)" = "$inode" ] || fail "the resume rewrote frame 4"
[ "$(ls -A slow)" = "$(printf 'f.0004.png\nf.0005.png')" ] ||
  fail "slow/ should hold frames 4 and 5 only, no temporary files: $(ls -A slow)"
step "ok"
