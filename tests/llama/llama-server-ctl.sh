#!/usr/bin/env bash
# Starts and stops a real llama.cpp llama-server on 127.0.0.1 serving a tiny random-weight
# vision-language model (make_tiny_vlm.py), for tests that need a real OpenAI-compatible
# multimodal server. Each STATE_DIR is one server; several can run at once.
#
#   llama-server-ctl.sh start   STATE_DIR [extra llama-server args...]   # prints the base URL
#   llama-server-ctl.sh stop    STATE_DIR
#   llama-server-ctl.sh restart STATE_DIR     # same port, same extra args
#   llama-server-ctl.sh status  STATE_DIR     # exit 0 and print the URL if running and healthy
#
# STATE_DIR gets: url (http://127.0.0.1:PORT/v1), port, pid, args (the extra args, NUL-separated),
# server.log (the server's stdout and stderr; a restart appends to it).
#
# Environment:
#   RAR_LLAMA_SERVER   llama-server binary (default: the cache tools/build-llama-server.sh builds)
#   RAR_LLAMA_CACHE    that cache's root (default ${XDG_CACHE_HOME:-$HOME/.cache}/rar-eval)
#   RAR_TINY_VLM_DIR   where tiny-llm.gguf and tiny-mmproj.gguf are, generated if absent
#                      (default $RAR_LLAMA_CACHE/tiny-vlm-<hash of make_tiny_vlm.py>)
#   RAR_GGUF_PY        llama.cpp's gguf-py directory for the generator (default: in the cache)
#   RAR_PYTHON         python with numpy for the generator (default /usr/bin/python3)
#   RAR_LLAMA_START_TIMEOUT   seconds to wait for GET /health to be ok (default 60)
#
# The defaults: -c 8192 --parallel 2 -t 1 --no-webui --seed 42 --alias tiny-vlm on 127.0.0.1 and
# --port 0 (the kernel picks a free port; llama-server logs "listening on http://127.0.0.1:PORT").
# Extra args come after the defaults, so they override them (e.g. -c 256, --api-key secret); an
# extra -a/--alias replaces tiny-vlm. With --parallel 2 and no --kv-unified each slot gets half
# of -c (at least 256): -c 8192 gives 4096 tokens per request.
set -euo pipefail

NODE_LLAMA_CPP_VERSION=3.22.3
cache_root=${RAR_LLAMA_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/rar-eval}
llama_dir="$cache_root/llama.cpp-node-llama-cpp-$NODE_LLAMA_CPP_VERSION"
bin=${RAR_LLAMA_SERVER:-$llama_dir/build/bin/llama-server}
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
# Keyed by the generator's content, so that a changed generator never reuses old weights.
model_dir=${RAR_TINY_VLM_DIR:-$cache_root/tiny-vlm-$(sha256sum "$here/make_tiny_vlm.py" | cut -c1-12)}
gguf_py=${RAR_GGUF_PY:-$llama_dir/src/gguf-py}
timeout_s=${RAR_LLAMA_START_TIMEOUT:-60}

die() { echo "llama-server-ctl: $*" >&2; exit 1; }

python_bin() {
  if [ -n "${RAR_PYTHON:-}" ]; then echo "$RAR_PYTHON"
  elif [ -x /usr/bin/python3 ]; then echo /usr/bin/python3
  else command -v python3 || die "no python3 for make_tiny_vlm.py"
  fi
}

ensure_model() {
  if [ -f "$model_dir/tiny-llm.gguf" ] && [ -f "$model_dir/tiny-mmproj.gguf" ]; then
    return
  fi
  mkdir -p "$model_dir"
  # the generator writes each file under a temporary name and renames it, the projector first,
  # so concurrent starters only ever see whole files
  "$(python_bin)" "$here/make_tiny_vlm.py" --gguf-py "$gguf_py" --out "$model_dir" >/dev/null ||
    die "make_tiny_vlm.py failed (gguf-py: $gguf_py)"
}

# true if $1 is the pid of a live llama-server
is_server_pid() {
  local pid=$1
  [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null || return 1
  [ -r "/proc/$pid/cmdline" ] || return 0
  tr '\0' ' ' <"/proc/$pid/cmdline" | grep -q llama-server
}

health_ok() { # $1 = port
  curl --noproxy '*' -s -o /dev/null -m 2 -w '%{http_code}' "http://127.0.0.1:$1/health" 2>/dev/null | grep -qx 200
}

log_tail() {
  echo "---- last lines of $state/server.log ----" >&2
  tail -n 30 "$state/server.log" >&2 || true
}

# launch STATE_DIR PORT ARGS...: start the server; echo its pid and port once healthy
launch() {
  local port=$1; shift
  local -a cmd=("$bin" -m "$model_dir/tiny-llm.gguf" --mmproj "$model_dir/tiny-mmproj.gguf"
                --host 127.0.0.1 --port "$port" -c 8192 --parallel 2 -t 1 --no-webui --seed 42)
  # the model's name in responses and /v1/models is its first alias, else the file's path;
  # llama-server keeps aliases in a sorted set, so add ours only when the caller names none
  local a has_alias=""
  for a in "$@"; do
    case "$a" in -a|--alias|--alias=*) has_alias=1 ;; esac
  done
  [ -n "$has_alias" ] || cmd+=(--alias tiny-vlm)
  cmd+=("$@")
  local start_ns now pid="" bound=""
  start_ns=$(date +%s%N)
  {
    printf '==== %s start:' "$(date -u +%Y-%m-%dT%H:%M:%SZ)"
    printf ' %q' "${cmd[@]}"
    printf '\n'
  } >>"$state/server.log"
  local logsize
  logsize=$(stat -c %s "$state/server.log")
  "${cmd[@]}" </dev/null >>"$state/server.log" 2>&1 &
  pid=$!
  echo "$pid" >"$state/pid"
  local deadline=$(( $(date +%s) + timeout_s ))
  while :; do
    if ! kill -0 "$pid" 2>/dev/null; then
      wait "$pid" 2>/dev/null || true
      rm -f "$state/pid"
      if tail -c +"$((logsize + 1))" "$state/server.log" | grep -q "couldn't bind HTTP server socket"; then
        return 2   # port taken
      fi
      echo "llama-server-ctl: llama-server exited during startup" >&2
      log_tail
      return 1
    fi
    if [ -z "$bound" ]; then
      bound=$(tail -c +"$((logsize + 1))" "$state/server.log" |
                sed -n 's#.*listening on http://127\.0\.0\.1:\([0-9][0-9]*\).*#\1#p' | head -n 1)
    fi
    if [ -n "$bound" ] && health_ok "$bound"; then
      break
    fi
    if [ "$(date +%s)" -ge "$deadline" ]; then
      echo "llama-server-ctl: llama-server not healthy after ${timeout_s}s (port ${bound:-unknown})" >&2
      kill "$pid" 2>/dev/null || true
      sleep 1
      kill -9 "$pid" 2>/dev/null || true
      rm -f "$state/pid"
      log_tail
      return 1
    fi
    sleep 0.1
  done
  now=$(date +%s%N)
  echo "$bound" >"$state/port"
  echo "http://127.0.0.1:$bound/v1" >"$state/url.tmp" && mv "$state/url.tmp" "$state/url"
  echo "llama-server-ctl: pid $pid ready on port $bound in $(( (now - start_ns) / 1000000 )) ms" >&2
  return 0
}

do_start() { # do_start PORT ARGS...
  local port=$1; shift
  if [ -f "$state/pid" ] && is_server_pid "$(cat "$state/pid")"; then
    die "a server is already running for $state (pid $(cat "$state/pid")); stop it first"
  fi
  [ -x "$bin" ] || die "no llama-server at $bin (run tools/build-llama-server.sh or set RAR_LLAMA_SERVER)"
  command -v curl >/dev/null || die "curl not found"
  ensure_model
  rm -f "$state/url" "$state/pid"
  local tries=1 rc
  [ "$port" = 0 ] || tries=20   # a fixed port (restart) may still be in use for a moment
  for (( i = 1; ; i++ )); do
    rc=0
    launch "$port" "$@" || rc=$?
    [ "$rc" = 0 ] && break
    if [ "$rc" = 2 ] && [ "$i" -lt "$tries" ]; then sleep 0.5; continue; fi
    if [ "$rc" = 2 ]; then
      echo "llama-server-ctl: port $port is in use" >&2
      log_tail
    fi
    exit 1
  done
  cat "$state/url"
}

do_stop() {
  local pid
  [ -f "$state/pid" ] || { rm -f "$state/url"; return 0; }
  pid=$(cat "$state/pid")
  if is_server_pid "$pid"; then
    kill -TERM "$pid" 2>/dev/null || true
    for (( i = 0; i < 100; i++ )); do   # 10 s, then SIGKILL
      kill -0 "$pid" 2>/dev/null || break
      sleep 0.1
    done
    if kill -0 "$pid" 2>/dev/null; then
      kill -KILL "$pid" 2>/dev/null || true
      for (( i = 0; i < 50; i++ )); do
        kill -0 "$pid" 2>/dev/null || break
        sleep 0.1
      done
    fi
  fi
  rm -f "$state/pid" "$state/url"
}

[ $# -ge 2 ] || { sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2; }
action=$1
state=$2
shift 2
mkdir -p "$state"
state=$(cd "$state" && pwd)

case "$action" in
  start)
    : >"$state/args"
    [ $# -eq 0 ] || printf '%s\0' "$@" >"$state/args"
    do_start 0 "$@"
    ;;
  stop)
    [ $# -eq 0 ] || die "stop takes no extra args"
    do_stop
    ;;
  restart)
    [ $# -eq 0 ] || die "restart takes no extra args (it reuses the ones start stored)"
    [ -f "$state/port" ] || die "no port recorded in $state (start it first)"
    port=$(cat "$state/port")
    args=()
    if [ -f "$state/args" ]; then
      while IFS= read -r -d '' a; do args+=("$a"); done <"$state/args"
    fi
    do_stop
    do_start "$port" ${args[@]+"${args[@]}"}
    ;;
  status)
    if [ -f "$state/pid" ] && is_server_pid "$(cat "$state/pid")" && [ -f "$state/port" ] &&
       health_ok "$(cat "$state/port")"; then
      cat "$state/url"
    else
      exit 1
    fi
    ;;
  *)
    die "unknown action '$action' (start, stop, restart, status)"
    ;;
esac
