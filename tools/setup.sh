#!/usr/bin/env bash
# Sets up rar-eval's main job on a fresh Debian 12 machine: installs the Debian packages it
# needs (tools/install-deps.sh), lays out the dataset under ./rar-data, fetches the CLIP
# tokenizer vocabulary, and builds ./build/rar-eval and its plugins (the target rar-main;
# nothing else: tools/test.sh builds the test suites). Each step is skipped when done, and
# the time of each is printed at the end.
#
#   tools/setup.sh              the main job: the offline predictors and every VLM method
#                               except CLIP retrieval (no libtorch)
#   tools/setup.sh --with-clip  also libtorch (install-deps.sh --with-clip) and the CLIP
#                               plugin librar_clip_torch.so (cmake -DRAR_WITH_CLIP=ON), which
#                               rag-images' default retriever needs; turns it on in a build/
#                               configured without it
#
# The build uses ccache when it is installed (tools/install-deps.sh installs it), so that a
# rebuild after `rm -rf build` in the same checkout compiles nothing that is unchanged, and
# tools/tu-time, which records what each file cost to compile (tools/check-tu-times).
# Debug information is line tables only (-g1: backtraces and perf still name file and
# line), which compiles about a third faster than full -g; for a debugger's view of
# variables: cmake -S . -B build -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O2 -g -DNDEBUG".
set -euo pipefail
cd "$(dirname "$0")/.."

with_clip=0
for arg in "$@"; do
  case "$arg" in
    --with-clip) with_clip=1 ;;
    -h | --help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "usage: tools/setup.sh [--with-clip]" >&2; exit 2 ;;
  esac
done

# step NAME COMMAND...: runs COMMAND and records its wall time for the summary.
step_names=() step_secs=()
step() {
  local name=$1 t0 t1
  shift
  t0=$(date +%s.%N)
  "$@"
  t1=$(date +%s.%N)
  step_names+=("$name")
  step_secs+=("$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.1f", b - a }')")
}
summary() {
  local rc=$? i total=0
  [ ${#step_names[@]} -gt 0 ] || exit "$rc"
  echo "setup: step times (s)"
  for i in "${!step_names[@]}"; do
    printf '  %-22s %8s\n' "${step_names[$i]}" "${step_secs[$i]}"
    total=$(awk -v a="$total" -v b="${step_secs[$i]}" 'BEGIN { print a + b }')
  done
  printf '  %-22s %8.1f\n' "total" "$total"
  [ "$rc" -eq 0 ] || echo "setup: failed after the steps above (exit $rc)" >&2
  exit "$rc"
}
trap summary EXIT

configure() {
  if [ -f build/build.ninja ]; then
    echo "setup: build/ is configured (the build re-runs CMake when a CMakeLists.txt changes)"
    [ "$with_clip" = 0 ] || cmake -S . -B build -DRAR_WITH_CLIP=ON >/dev/null
    return
  fi
  local args=(-S . -B build -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo
              "-DCMAKE_C_FLAGS_RELWITHDEBINFO=-O2 -g1 -DNDEBUG"
              "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O2 -g1 -DNDEBUG"
              -DRAR_BUILD_TESTS=OFF  # tools/test.sh turns the suites on
              -DRAR_WITH_CLIP="$([ "$with_clip" = 1 ] && echo ON || echo OFF)")
  # tools/tu-time records each file's compile CPU time for tools/check-tu-times.
  local launcher="$PWD/tools/tu-time"
  command -v ccache >/dev/null && launcher+=";ccache"
  args+=("-DCMAKE_C_COMPILER_LAUNCHER=$launcher" "-DCMAKE_CXX_COMPILER_LAUNCHER=$launcher")
  cmake "${args[@]}"
}

deps_args=()
[ "$with_clip" = 0 ] || deps_args=(--with-clip)
step install-deps bash tools/install-deps.sh "${deps_args[@]}"
step fetch-data bash tools/fetch-data.sh
step "fetch-clip (vocab)" bash tools/fetch-clip.sh --vocab-only  # no weights
step configure configure
step "build (rar-main)" cmake --build build -j"$(nproc)" --target rar-main
