#!/bin/bash
# One chunk of a sequence per task of a Slurm job array:
#   sbatch --array=0-7 tools/slurm/render.sbatch SEQUENCE [render flags]
# Task SLURM_ARRAY_TASK_ID renders chunk SLURM_ARRAY_TASK_ID of SLURM_ARRAY_TASK_COUNT: array ids
# count from 0, as `deformray render --chunk K/N` does, so the id is passed through unchanged.
# To re-run some chunks of an N-chunk split (--array=3,5) set DEFORMRAY_CHUNKS=N, because a
# partial array's task count is not N; tools/slurm/submit.sh always sets it.
# Every task renders with --resume: a requeued or resubmitted task skips the frames already
# complete and renders the rest. DEFORMRAY_BIN names the binary (default: deformray on PATH).
# Assets, the sequence file and the output must be on a filesystem every node shares.
#SBATCH --job-name=deformray
#SBATCH --output=deformray-%A_%a.log
set -euo pipefail

fail() {
  echo "render.sbatch: $*" >&2
  exit 2
}
[ -n "${SLURM_ARRAY_TASK_ID:-}" ] ||
  fail "not a job array task: submit with sbatch --array=0-(N-1) render.sbatch SEQUENCE"
[ $# -ge 1 ] || fail "usage: sbatch --array=0-(N-1) render.sbatch SEQUENCE [render flags]"
sequence=$1
shift

chunks=${DEFORMRAY_CHUNKS:-}
if [ -z "$chunks" ]; then
  min=${SLURM_ARRAY_TASK_MIN:?} max=${SLURM_ARRAY_TASK_MAX:?} count=${SLURM_ARRAY_TASK_COUNT:?}
  if [ "$min" -ne 0 ] || [ "$max" -ne $((count - 1)) ]; then
    fail "array $min-$max is not 0-(N-1) (resubmitting some chunks?): set DEFORMRAY_CHUNKS=N"
  fi
  chunks=$count
fi

# As many threads as CPUs the task was given (with task/none nothing else would hold it there).
threads=()
case " $* " in
  *" --threads "* | *" --threads="*) ;;
  *) [ -z "${SLURM_CPUS_PER_TASK:-}" ] || threads=(--threads "$SLURM_CPUS_PER_TASK") ;;
esac

echo "render.sbatch: job ${SLURM_ARRAY_JOB_ID}_$SLURM_ARRAY_TASK_ID on $(uname -n): chunk" \
  "$SLURM_ARRAY_TASK_ID/$chunks of $sequence"
exec "${DEFORMRAY_BIN:-deformray}" render "$sequence" --chunk "$SLURM_ARRAY_TASK_ID/$chunks" \
  --resume -q "${threads[@]}" "$@"
