#!/usr/bin/env bash
# Builds the libFuzzer targets with clang (address + undefined sanitizers) and runs each
# for a bounded time. Seeds come from the real data and from tests/fuzz/seeds/<target>/;
# a crashing input is saved under build-fuzz/crashes/<target>/ — copy it into
# tests/bad-inputs/ as a regression test.
#   tools/fuzz.sh [SECONDS_PER_TARGET=60] [TARGET...]
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-60}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(fuzz_dataset fuzz_predictions fuzz_parse fuzz_config)
data=${RAR_DATA:-rar-data}

CC=clang CXX=clang++ cmake -S . -B build-fuzz -G Ninja -DRAR_FUZZ=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
cmake --build build-fuzz -j2 --target "${targets[@]}"

status=0
for t in "${targets[@]}"; do
  corpus=build-fuzz/corpus/$t crashes=build-fuzz/crashes/$t
  mkdir -p "$corpus" "$crashes"
  [ -d "tests/fuzz/seeds/$t" ] && cp -n tests/fuzz/seeds/"$t"/* "$corpus"/ 2>/dev/null || true
  case $t in
    fuzz_dataset) [ -f "$data/main_data.json" ] && cp -n "$data/main_data.json" "$corpus/real_main_data.json" || true ;;
  esac
  for f in tests/bad-inputs/"${t#fuzz_}"/*; do [ -f "$f" ] && cp -n "$f" "$corpus"/ || true; done
  echo "fuzz: $t for ${secs}s"
  if ! "build-fuzz/tests/fuzz/$t" -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 \
        -artifact_prefix="$crashes/" -print_final_stats=1 "$corpus" 2> "build-fuzz/$t.log"; then
    echo "fuzz: $t FOUND A PROBLEM: see build-fuzz/$t.log and $crashes/"
    status=1
  fi
  grep -E "stat::number_of_executed_units|cov:" "build-fuzz/$t.log" | tail -2 || true
done
exit $status
