#!/usr/bin/env bash
# ctest slurm.arrays: tools/slurm on a real Slurm cluster of one node (22.05 on Debian 12),
# started here by slurm-cluster.sh (munged, slurmctld, slurmd as root, every file in this
# test's temp dir, free ports) and stopped by pid at the end, also on failure.
#
#   slurm_test.sh RAR_EVAL SLURM_FIXTURE_DATA FAKE_VLM_SERVER SOURCE_DIR
#
# On the fixture dataset (6 items; slurm-fixture-data writes it), with one work dir shared
# by every task, it checks:
#   1. offline: tools/slurm/submit queues a 4-task array of the offline predictors and its
#      merge job (afterok): every task and the merge end COMPLETED, and the merged tables.md,
#      tables.csv and summary.json are byte-identical to one unsharded run's;
#   2. incomplete: an array of tasks 0, 1 and 3 of 4 (--tasks 0,1,3): its merge job fails
#      with exit 2 and its log names "shard 2/4 is missing"; a --merge-only --allow-partial
#      job then writes the tables with summary.json's missing_shards ["2/4"]; shard 2 run
#      alone (--tasks 2) and its merge then give the unsharded run's tables;
#   3. VLM: a 3-task array against the fake server (tests/fake_vlm_server, 2 s an answer,
#      one request at a time, a response cache per shard): task 1 is cancelled (scancel)
#      after its first answers and before its last, then requeued (scontrol requeue); it
#      starts again (a second run line in its results.jsonl), asks none of the pairs it had
#      finished again, and finishes; the merge job of the array is left DependencyNeverSatisfied
#      by the cancel (Slurm's afterok on an array remembers a cancelled task), so a
#      --merge-only job merges, and its tables equal those of an uninterrupted run. The fake
#      server answered every pair once, plus at most the one in flight at the cancel.
# States are polled (scontrol, squeue) against generous deadlines, never waited for by a
# fixed sleep. Not root, or Slurm/munge not installed: exit 77 (ctest: skipped), but a
# failure when CI=true. The temp dir is removed when the test passes, kept when it fails.
set -euo pipefail
rar_eval=$1 make_fixture=$2 fake_server=$3 src=$4
slurm_dir=$src/tools/slurm
export RAR_EVAL=$rar_eval  # the jobs run the binary under test
cluster_ctl=$src/tests/slurm/slurm-cluster.sh
DEADLINE_S=${RAR_SLURM_TEST_DEADLINE:-300}  # for each state waited for

skip() {
  echo "slurm test: $*"
  [ "${CI:-}" = "true" ] && exit 1
  exit 77
}
[ "$(id -u)" -eq 0 ] || skip "needs root (slurmd and slurmctld run as SlurmUser=root)"
for c in munged mungekey slurmctld slurmd sbatch squeue scontrol scancel sinfo python3; do
  command -v "$c" >/dev/null ||
    skip "$c not found (tools/install-deps.sh --test installs slurmctld slurmd slurm-client munge)"
done

tmp=$(mktemp -d "${TMPDIR:-/tmp}/rar-slurm-test-XXXXXX")
server_pid=""
finish() {
  local rc=$?
  if [ -n "$server_pid" ] && kill -0 "$server_pid" 2>/dev/null; then
    kill -TERM "$server_pid" 2>/dev/null || true
    wait "$server_pid" 2>/dev/null || true
  fi
  rm -f "$tmp/fake.pid"
  "$cluster_ctl" stop "$tmp/cluster" || true
  if [ $rc = 0 ]; then rm -rf "$tmp"; else echo "slurm test: kept $tmp (logs: cluster/*.log, */logs/)"; fi
  exit $rc
}
trap finish EXIT
trap 'exit 1' INT TERM
# Killed outright (ctest's TIMEOUT), this script runs no trap: a watchdog in its own session
# then stops the fake server and the cluster, by the pids recorded, once this process is gone.
setsid bash -c 'while kill -0 "$1" 2>/dev/null; do sleep 1; done
  [ -s "$2/fake.pid" ] && kill -TERM "$(cat "$2/fake.pid")" 2>/dev/null
  [ -d "$2/cluster" ] && "$3" stop "$2/cluster"' watchdog $$ "$tmp" "$cluster_ctl" \
  </dev/null >/dev/null 2>&1 &

failures=0
check() {  # check DESCRIPTION COMMAND...: PASS or FAIL, and go on
  local what=$1
  shift
  if "$@"; then echo "PASS $what"; else echo "FAIL $what"; failures=$((failures + 1)); fi
}
fatal() { echo "FAIL $*"; exit 1; }
now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

# field FIELD JOB: FIELD=value of the job (an array task as A_i) from scontrol
field() { scontrol -o show job "$2" 2>/dev/null | head -1 | tr ' ' '\n' | sed -n "s/^$1=//p"; }
terminal() {
  case "$1" in COMPLETED | FAILED | CANCELLED | TIMEOUT | NODE_FAIL | OUT_OF_MEMORY | BOOT_FAIL | DEADLINE | PREEMPTED) return 0 ;; esac
  return 1
}
# wait_for WHAT COMMAND...: polls COMMAND until it succeeds, or fails after DEADLINE_S
wait_for() {
  local what=$1 deadline=$((SECONDS + DEADLINE_S))
  shift
  until "$@"; do
    [ $SECONDS -lt $deadline ] || { echo "slurm test: $what: not after ${DEADLINE_S} s"; squeue || true; return 1; }
    sleep 0.2
  done
}
job_done() { terminal "$(field JobState "$1")"; }
# every task of array A has ended (no line of it pending, running or completing)
array_done() {
  local states
  states=$(scontrol -o show job "$1" 2>/dev/null | tr ' ' '\n' | sed -n 's/^JobState=//p')
  [ -n "$states" ] || return 1
  for s in $states; do terminal "$s" || return 1; done
}
task_states() {  # "i=STATE:EXIT ..." of array A, by task index
  scontrol -o show job "$1" | awk '{ for (i = 1; i <= NF; ++i) { split($i, kv, "="); f[kv[1]] = substr($i, length(kv[1]) + 2) }
    print f["ArrayTaskId"] "=" f["JobState"] ":" f["ExitCode"] }' | sort -n | tr '\n' ' '
}
ids_of() {  # the array and merge job ids submit printed
  array=$(sed -n 's/^array job \([0-9]*\):.*/\1/p' "$1")
  merge=$(sed -n 's/^merge job \([0-9]*\):.*/\1/p' "$1")
}
# item lines of a results.jsonl (its writer's compact JSON), 0 before the file exists; cheap,
# since the cancel of test 3 polls it
item_lines() { if [ -f "$1" ]; then grep -c '"type":"item"' "$1" || true; else echo 0; fi; }
between() { [ "$1" -ge "$2" ] && [ "$1" -le "$3" ]; }
same() { cmp -s "$1" "$2" || { echo "slurm test: $1 and $2 differ:"; diff "$1" "$2" | head -20; return 1; }; }

echo "slurm test: temp dir $tmp"
items=$("$make_fixture" "$tmp/data")
G=(--data "$tmp/data" --work "$tmp/work")
t=$(now)
export SLURM_CONF
SLURM_CONF=$("$cluster_ctl" start "$tmp/cluster") || fatal "the cluster did not start"
echo "slurm test: cluster up in $(since "$t") s: $(sinfo -h -o '%P %D %c %m %t')"

# --- 1. offline predictors: a 4-task array and its merge = one unsharded run ----------------
# shellcheck disable=SC2054  # the commas are rar-eval's lists
PRED=(run --method complete,chain,star,geometric,shape-prior --items "$items" --progress plain)
"$rar_eval" "${G[@]}" "${PRED[@]}" --out "$tmp/offline-whole" >"$tmp/offline-whole.log" 2>&1 ||
  fatal "the unsharded offline run failed: $(tail -5 "$tmp/offline-whole.log")"
t=$(now)
"$slurm_dir/submit" --shards 4 --results "$tmp/offline" -- "${G[@]}" "${PRED[@]}" >"$tmp/offline.submit"
cat "$tmp/offline.submit"
ids_of "$tmp/offline.submit"
[ -n "$array" ] && [ -n "$merge" ] || fatal "submit printed no job ids"
wait_for "offline merge job $merge ended" job_done "$merge" || fatal "offline merge job did not end"
wait_for "offline array $array ended" array_done "$array" || fatal "offline array did not end"
echo "slurm test: offline: 4-task array + merge in $(since "$t") s from submit; tasks $(task_states "$array")"
check "offline: every task COMPLETED with exit 0" [ "$(task_states "$array")" = "0=COMPLETED:0:0 1=COMPLETED:0:0 2=COMPLETED:0:0 3=COMPLETED:0:0 " ]
check "offline: merge job COMPLETED with exit 0" [ "$(field JobState "$merge"):$(field ExitCode "$merge")" = "COMPLETED:0:0" ]
check "offline: 30 item lines (6 items x 5 predictors) merged" [ "$(item_lines "$tmp/offline/merged/results.jsonl")" = 30 ]
for f in tables.md tables.csv summary.json; do
  check "offline: merged $f byte-identical to the unsharded run's" same "$tmp/offline/merged/$f" "$tmp/offline-whole/$f"
done

# --- 2. an incomplete array: its merge names the missing shard ------------------------------
t=$(now)
"$slurm_dir/submit" --shards 4 --tasks 0,1,3 --results "$tmp/partial" -- "${G[@]}" "${PRED[@]}" >"$tmp/partial.submit"
cat "$tmp/partial.submit"
ids_of "$tmp/partial.submit"
wait_for "partial merge job $merge ended" job_done "$merge" || fatal "partial merge job did not end"
echo "slurm test: incomplete: 3 of 4 tasks + merge in $(since "$t") s; tasks $(task_states "$array")"
check "incomplete: merge job FAILED with exit 2" [ "$(field JobState "$merge"):$(field ExitCode "$merge")" = "FAILED:2:0" ]
check "incomplete: the merge's log names shard 2/4 as missing" grep -q "shard 2/4 is missing" "$tmp/partial/logs/merge-$merge.out"
check "incomplete: nothing merged" [ ! -e "$tmp/partial/merged/results.jsonl" ]
"$slurm_dir/submit" --merge-only --allow-partial --shards 4 --results "$tmp/partial" -- "${G[@]}" >"$tmp/partial-merge.submit"
cat "$tmp/partial-merge.submit"
ids_of "$tmp/partial-merge.submit"
wait_for "partial --allow-partial merge job $merge ended" job_done "$merge" || fatal "--allow-partial merge did not end"
check "incomplete: --allow-partial merge COMPLETED" [ "$(field JobState "$merge"):$(field ExitCode "$merge")" = "COMPLETED:0:0" ]
check "incomplete: summary.json's missing_shards is [\"2/4\"]" python3 -c '
import json, sys
sys.exit(json.load(open(sys.argv[1])).get("missing_shards") != ["2/4"])' "$tmp/partial/merged/summary.json"
# the missing shard run on its own (--tasks 2), and its merge: the whole run's tables
"$slurm_dir/submit" --shards 4 --tasks 2 --results "$tmp/partial" -- "${G[@]}" "${PRED[@]}" >"$tmp/rerun.submit"
cat "$tmp/rerun.submit"
ids_of "$tmp/rerun.submit"
wait_for "rerun merge job $merge ended" job_done "$merge" || fatal "the merge after the rerun of shard 2 did not end"
check "incomplete: after shard 2 is run alone, its merge COMPLETED" [ "$(field JobState "$merge"):$(field ExitCode "$merge")" = "COMPLETED:0:0" ]
for f in tables.md summary.json; do
  check "incomplete: after the rerun, merged $f byte-identical to the unsharded run's" same "$tmp/partial/merged/$f" "$tmp/offline-whole/$f"
done

# --- 3. VLM: a 3-task array, one task cancelled mid-run and requeued -------------------------
"$fake_server" --delay-ms 2000 --model fake-vlm --port-file "$tmp/fake.port" >"$tmp/fake.log" 2>&1 &
server_pid=$!
echo "$server_pid" >"$tmp/fake.pid"
wait_for "fake server's port file" test -s "$tmp/fake.port" || fatal "the fake server did not start"
url=http://127.0.0.1:$(cat "$tmp/fake.port")/v1
# shellcheck disable=SC2054
VLM=(run --method zero-shot,cover-page,oracle --items "$items" --base-url "$url" --model fake-vlm
     --api-key-env "" --progress plain)
# the uninterrupted run: its own cache, 6 requests at a time
t=$(now)
"$rar_eval" "${G[@]}" "${VLM[@]}" --concurrency 6 --cache "$tmp/vlm-whole-cache.sqlite" \
  --out "$tmp/vlm-whole" >"$tmp/vlm-whole.log" 2>&1 ||
  fatal "the uninterrupted VLM run failed: $(tail -5 "$tmp/vlm-whole.log")"
echo "slurm test: VLM: the uninterrupted run (18 pairs, 6 at a time) took $(since "$t") s"
t=$(now)
"$slurm_dir/submit" --shards 3 --cache-per-shard --results "$tmp/vlm" -- "${G[@]}" "${VLM[@]}" \
  --concurrency 1 >"$tmp/vlm.submit"
cat "$tmp/vlm.submit"
ids_of "$tmp/vlm.submit"
shard1=$tmp/vlm/shard-1/results.jsonl
task1_started() { [ "$(field JobState "${array}_1")" = RUNNING ] && [ "$(item_lines "$shard1")" -ge 1 ]; }
wait_for "task 1 running with an answer" task1_started || fatal "task 1 never ran"
scancel "${array}_1"
wait_for "task 1 cancelled" job_done "${array}_1" || fatal "task 1 did not end after scancel"
before=$(item_lines "$shard1")
state=$(field JobState "${array}_1")
echo "slurm test: VLM: task 1 $state after $before of 6 pairs, $(since "$t") s after submit"
check "VLM: task 1 CANCELLED by scancel" [ "$state" = CANCELLED ]
check "VLM: task 1 was cancelled mid-run (1 to 5 of its 6 pairs written, here $before)" between "$before" 1 5
cp "$shard1" "$tmp/shard1-at-cancel.jsonl"
scontrol requeue "${array}_1"
wait_for "task 1 requeued and done" job_done "${array}_1" || fatal "task 1 did not end after its requeue"
wait_for "VLM array $array ended" array_done "$array" || fatal "VLM array did not end"
echo "slurm test: VLM: array done $(since "$t") s after submit (requeue waits cred_expire + 1 s); tasks $(task_states "$array")"
check "VLM: every task COMPLETED with exit 0 (task 1 after its requeue)" [ "$(task_states "$array")" = "0=COMPLETED:0:0 1=COMPLETED:0:0 2=COMPLETED:0:0 " ]
check "VLM: task 1 ran twice (Restarts=1)" [ "$(field Restarts "${array}_1")" = 1 ]
check "VLM: task 1 resumed: two run lines, the pairs finished before the cancel kept and not asked again, 6 ok in the end" \
  python3 - "$tmp/shard1-at-cancel.jsonl" "$shard1" <<'EOF'
import json, sys
def lines(p):
    return [json.loads(l) for l in open(p) if l.strip()]
before, after = lines(sys.argv[1]), lines(sys.argv[2])
ok = True
if after[:len(before)] != before:
    print("the lines written before the cancel were changed"); ok = False
runs = [l for l in after if l.get("type") == "run"]
if len(runs) != 2:
    print("run lines:", len(runs)); ok = False
key = lambda l: (l["config"], l["item"])
done_before = {key(l) for l in before if l.get("type") == "item" and l["status"] == "ok"}
again = [key(l) for l in after[len(before):] if l.get("type") == "item" and key(l) in done_before]
if again:
    print("asked again after the requeue:", again); ok = False
final = {key(l) for l in after if l.get("type") == "item" and l["status"] == "ok"}
if len(final) != 6:
    print("ok pairs:", len(final)); ok = False
sys.exit(0 if ok else 1)
EOF
reason_is() { [ "$(field Reason "$1")" = "$2" ]; }
check "VLM: the array's afterok merge job is left DependencyNeverSatisfied by the cancelled task" \
  wait_for "merge $merge DependencyNeverSatisfied" reason_is "$merge" DependencyNeverSatisfied
scancel "$merge"
"$slurm_dir/submit" --merge-only --shards 3 --results "$tmp/vlm" -- "${G[@]}" >"$tmp/vlm-merge.submit"
cat "$tmp/vlm-merge.submit"
ids_of "$tmp/vlm-merge.submit"
wait_for "VLM merge job $merge ended" job_done "$merge" || fatal "VLM merge job did not end"
echo "slurm test: VLM: merged $(since "$t") s after submit"
check "VLM: merge job COMPLETED with exit 0" [ "$(field JobState "$merge"):$(field ExitCode "$merge")" = "COMPLETED:0:0" ]
for f in tables.md tables.csv summary.json; do
  check "VLM: merged $f byte-identical to the uninterrupted run's" same "$tmp/vlm/merged/$f" "$tmp/vlm-whole/$f"
done
kill -TERM "$server_pid"
wait "$server_pid" || true
server_pid=""
rm -f "$tmp/fake.pid"
served=$(sed -n 's/^served \([0-9]*\) requests.*/\1/p' "$tmp/fake.log")
echo "slurm test: the fake server answered $served completion requests (18 uninterrupted + 18 sharded + the one in flight at the cancel, if any)"
check "VLM: every pair asked once (36 requests, 37 with one cut by the cancel; here $served)" \
  between "${served:-0}" 36 37

if [ $failures -gt 0 ]; then
  echo "slurm test: $failures checks failed"
  exit 1
fi
echo "slurm test: all checks passed"
