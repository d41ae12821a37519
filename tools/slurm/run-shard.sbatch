#!/usr/bin/env bash
#SBATCH --job-name=rar-run
#SBATCH --requeue
#SBATCH --open-mode=append
# One shard of a `rar-eval run` per task of a Slurm array (docs/CLUSTER.md).
#
#   sbatch --array=0-<N-1> tools/slurm/run-shard.sbatch [--shards N] [--cache-per-shard] \
#       RESULTS_DIR [rar-eval global flags] run [run flags]
#
# Task i runs `rar-eval [global flags] run [run flags] --shard i/N --out RESULTS_DIR/shard-i`.
# N is --shards, else the array's task count (then the array must be 0..N-1). Give --shards
# when the array holds only some of the shards (rerunning shard 2 of 4: --array=2 --shards 4).
# --cache-per-shard adds --cache RESULTS_DIR/shard-i/vlm-cache.sqlite: each task its own
# response cache (needed when tasks on different nodes would share <work>/vlm-cache.sqlite
# over a network file system, where SQLite's WAL does not work).
#
# Resume: the job is --requeue, and a requeued (or resubmitted) task runs the same command,
# which resumes RESULTS_DIR/shard-i/results.jsonl: finished pairs are not asked again.
# --open-mode=append keeps the log of every start of the task in one file.
# The exit status is rar-eval's (0: every pair finished; see docs/VLM.md, "Exit code"), so a
# merge job queued with --dependency=afterok (tools/slurm/submit) runs only when all did.
#
# Environment: RAR_EVAL the rar-eval binary (default: rar-eval on PATH; tools/slurm/submit
# sets it to the checkout's build/rar-eval).
set -euo pipefail

# the comment at the top of this file
usage() { awk 'NR > 1 && /^#SBATCH/ { next } NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; }
die() {
  echo "run-shard: $*" >&2
  exit 2
}

shards="" cache_per_shard=0
while [ $# -gt 0 ]; do
  case "$1" in
    -h | --help) usage; exit 0 ;;
    --shards) [ $# -ge 2 ] || die "--shards needs a value"; shards=$2; shift 2 ;;
    --shards=*) shards=${1#--shards=}; shift ;;
    --cache-per-shard) cache_per_shard=1; shift ;;
    --) shift; break ;;
    -*) die "unknown option '$1' (before RESULTS_DIR: --shards N, --cache-per-shard)" ;;
    *) break ;;
  esac
done
[ $# -ge 1 ] || die "no RESULTS_DIR given (usage: --help)"
results=$1
shift
have_run=0
for a in "$@"; do
  case "$a" in
    run) have_run=1 ;;
    --shard | --shard=* | --out | --out=*)
      [ "$have_run" = 0 ] || die "'$a': the task sets --shard and --out itself (RESULTS_DIR/shard-i)" ;;
  esac
done
[ "$have_run" = 1 ] || die "no 'run' among the rar-eval arguments: RESULTS_DIR [global flags] run [run flags]"

[ -n "${SLURM_ARRAY_TASK_ID:-}" ] ||
  die "not a task of a Slurm array (SLURM_ARRAY_TASK_ID is unset): submit with sbatch --array=0-<N-1>, or use tools/slurm/submit"
task=$SLURM_ARRAY_TASK_ID
if [ -z "$shards" ]; then
  count=${SLURM_ARRAY_TASK_COUNT:?} min=${SLURM_ARRAY_TASK_MIN:?} max=${SLURM_ARRAY_TASK_MAX:?}
  [ "$min" = 0 ] && [ "$max" = $((count - 1)) ] ||
    die "the array is tasks $min..$max ($count tasks), not 0..$((count - 1)): give --shards N (the whole split) when the array holds only some shards"
  shards=$count
fi
case "$shards" in '' | *[!0-9]*) die "--shards '$shards' is not a positive integer" ;; esac
[ "$shards" -ge 1 ] || die "--shards must be at least 1"
[ "$task" -lt "$shards" ] || die "array task $task is not a shard of $shards (0..$((shards - 1)))"

rar_eval=${RAR_EVAL:-$(command -v rar-eval || true)}
[ -n "$rar_eval" ] && [ -x "$rar_eval" ] ||
  die "rar-eval not found: set RAR_EVAL to the binary (tools/slurm/submit does) or put it on PATH"

out=$results/shard-$task
mkdir -p "$out"
extra=(--shard "$task/$shards" --out "$out")
[ "$cache_per_shard" = 0 ] || extra+=(--cache "$out/vlm-cache.sqlite")
echo "run-shard: shard $task/$shards, job ${SLURM_ARRAY_JOB_ID:-?}_${task} (job id ${SLURM_JOB_ID:-?}), start $((${SLURM_RESTART_COUNT:-0} + 1)), on $(hostname -s) at $(date -u +%FT%TZ)"
echo "run-shard: $rar_eval $* ${extra[*]}"
exec "$rar_eval" "$@" "${extra[@]}"
