#!/usr/bin/env bash
#SBATCH --job-name=rar-merge
# Joins the shards of a tools/slurm/run-shard.sbatch array into one results dir
# (docs/CLUSTER.md); queued by tools/slurm/submit with --dependency=afterok on the array.
#
#   sbatch tools/slurm/merge.sbatch [--shards N] [--allow-partial] RESULTS_DIR [rar-eval global flags]
#
# Runs `rar-eval [global flags] merge RESULTS_DIR/shard-<i>... --out RESULTS_DIR/merged` over
# the shard dirs that hold a results.jsonl (i < N with --shards, else every shard-<i>).
# rar-eval merge reads the split from the shards' run lines, so a shard that is absent (a task
# that never ran or whose dir was lost) is an error naming it, "shard 2/4 is missing", exit 2,
# unless --allow-partial, which writes the tables with its items counted as missing
# (summary.json: missing_shards). Give the global flags of the run (--data, --work), which
# the tables need. Also runs outside Slurm: bash tools/slurm/merge.sbatch ...
#
# Environment: RAR_EVAL the rar-eval binary (default: rar-eval on PATH).
set -euo pipefail

# the comment at the top of this file
usage() { awk 'NR > 1 && /^#SBATCH/ { next } NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; }
die() {
  echo "merge: $*" >&2
  exit 2
}

shards="" partial=()
while [ $# -gt 0 ]; do
  case "$1" in
    -h | --help) usage; exit 0 ;;
    --shards) [ $# -ge 2 ] || die "--shards needs a value"; shards=$2; shift 2 ;;
    --shards=*) shards=${1#--shards=}; shift ;;
    --allow-partial) partial=(--allow-partial); shift ;;
    --) shift; break ;;
    -*) die "unknown option '$1' (before RESULTS_DIR: --shards N, --allow-partial)" ;;
    *) break ;;
  esac
done
[ $# -ge 1 ] || die "no RESULTS_DIR given (usage: --help)"
results=$1
shift
for a in "$@"; do
  case "$a" in
    run | merge) die "'$a' among the global flags: give only rar-eval's global flags (--data, --work) after RESULTS_DIR" ;;
  esac
done
[ -d "$results" ] || die "RESULTS_DIR '$results' does not exist"
if [ -n "$shards" ]; then
  case "$shards" in '' | *[!0-9]*) die "--shards '$shards' is not a positive integer" ;; esac
  [ "$shards" -ge 1 ] || die "--shards must be at least 1"
fi

inputs=() absent=()
if [ -n "$shards" ]; then
  for ((i = 0; i < shards; ++i)); do
    if [ -f "$results/shard-$i/results.jsonl" ]; then inputs+=("$results/shard-$i"); else absent+=("shard-$i"); fi
  done
else
  # shard-<i> in numeric order
  while IFS= read -r d; do
    [ -f "$d/results.jsonl" ] && inputs+=("$d")
  done < <(find "$results" -mindepth 1 -maxdepth 1 -type d -name 'shard-[0-9]*' | sort -t- -k2 -n)
fi
[ ${#inputs[@]} -gt 0 ] || die "no shard results in $results (no shard-<i>/results.jsonl)"
[ ${#absent[@]} -eq 0 ] || echo "merge: no results.jsonl in ${absent[*]} of $results" >&2

rar_eval=${RAR_EVAL:-$(command -v rar-eval || true)}
[ -n "$rar_eval" ] && [ -x "$rar_eval" ] ||
  die "rar-eval not found: set RAR_EVAL to the binary (tools/slurm/submit does) or put it on PATH"

echo "merge: ${#inputs[@]} shard dirs of $results into $results/merged, job ${SLURM_JOB_ID:-(not in Slurm)} at $(date -u +%FT%TZ)"
exec "$rar_eval" "$@" merge "${inputs[@]}" --out "$results/merged" "${partial[@]}"
