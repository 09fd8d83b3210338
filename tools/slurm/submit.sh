#!/usr/bin/env bash
# Submits a sequence as an N-task Slurm job array, one chunk of its frames per task
# (tools/slurm/render.sbatch), and prints the job id (sbatch --parsable):
#   tools/slurm/submit.sh SEQUENCE N [sbatch args] [-- render flags]
#   tools/slurm/submit.sh sequences/large.toml 16 --mem=3G --time=0:30:00 -- -o /shared/out/large.####.exr
# sbatch args go to sbatch (--partition, --mem, --time, --cpus-per-task, --wait, ...); render
# flags after `--` go to every task's `deformray render` (-o, --resolution, --samples, ...).
# To resubmit the chunks `deformray verify` names, pass its --array=LIST line as an sbatch arg;
# the chunk numbering stays that of N. DEFORMRAY_BIN defaults to this checkout's build/deformray.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)

fail() {
  echo "submit.sh: $*" >&2
  exit 2
}
[ $# -ge 2 ] || fail "usage: submit.sh SEQUENCE N [sbatch args] [-- render flags]"
sequence=$1 chunks=$2
shift 2
[ -f "$sequence" ] || fail "$sequence: no such sequence file"
[[ $chunks =~ ^[1-9][0-9]*$ ]] || fail "N: expected a whole number of chunks >= 1, got '$chunks'"

array="--array=0-$((chunks - 1))"
sbatch_args=()
render_args=()
while [ $# -gt 0 ]; do
  case $1 in
    --) shift; render_args=("$@"); break ;;
    --array=*) array=$1 ;;
    --array | -a) [ $# -ge 2 ] || fail "$1 needs a list"; array="--array=$2"; shift ;;
    -a*) array="--array=${1#-a}" ;;
    *) sbatch_args+=("$1") ;;
  esac
  shift
done

bin=${DEFORMRAY_BIN:-$here/../../build/deformray}
[ -x "$bin" ] || fail "$bin: no deformray binary (build it, or set DEFORMRAY_BIN)"
DEFORMRAY_BIN=$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")
export DEFORMRAY_BIN DEFORMRAY_CHUNKS=$chunks
exec sbatch --parsable "$array" "${sbatch_args[@]}" "$here/render.sbatch" "$sequence" "${render_args[@]}"
