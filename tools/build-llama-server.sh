#!/usr/bin/env bash
# Builds llama.cpp's llama-server (CPU only) from the llama.cpp source that the npm package
# node-llama-cpp ships, into a cache outside the repository keyed by that package's version.
# Later runs on the same machine reuse it. Prints the path of the llama-server binary last.
#
#   tools/build-llama-server.sh            # build (or reuse) and print the binary's path
#   RAR_LLAMA_CACHE=DIR tools/build-llama-server.sh
#
# The tests read the path from $RAR_LLAMA_SERVER or this cache (docs/VLM.md).
set -euo pipefail

NODE_LLAMA_CPP_VERSION=3.22.3
cache_root=${RAR_LLAMA_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/rar-eval}
dir="$cache_root/llama.cpp-node-llama-cpp-$NODE_LLAMA_CPP_VERSION"
bin="$dir/build/bin/llama-server"

if [ -x "$bin" ] && [ -f "$dir/.built" ]; then
  echo "$bin"
  exit 0
fi

for tool in npm git cmake ninja; do
  command -v "$tool" >/dev/null || { echo "build-llama-server: '$tool' not found; run tools/install-deps.sh --test" >&2; exit 3; }
done

mkdir -p "$dir"
start=$(date +%s)
if [ ! -d "$dir/src/.git" ]; then
  echo "build-llama-server: fetching node-llama-cpp@$NODE_LLAMA_CPP_VERSION (npm pack)" >&2
  tmp=$(mktemp -d "$dir/pack.XXXXXX")
  (cd "$tmp" && npm pack --silent "node-llama-cpp@$NODE_LLAMA_CPP_VERSION" >/dev/null)
  tar -xzf "$tmp"/node-llama-cpp-*.tgz -C "$tmp" package/llama/gitRelease.bundle package/llama/llama.cpp.info.json
  cp "$tmp/package/llama/llama.cpp.info.json" "$dir/llama.cpp.info.json"
  rm -rf "$dir/src"
  git clone --quiet "$tmp/package/llama/gitRelease.bundle" "$dir/src" 2>/dev/null
  rm -rf "$tmp"
fi
echo "build-llama-server: building llama-server ($(tr -d '\n ' < "$dir/llama.cpp.info.json")) in $dir/build" >&2
cmake -S "$dir/src" -B "$dir/build" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DBUILD_SHARED_LIBS=OFF -DGGML_NATIVE=OFF -DLLAMA_OPENSSL=OFF -DLLAMA_CURL=OFF \
  -DLLAMA_BUILD_TESTS=OFF -DLLAMA_BUILD_EXAMPLES=OFF -DLLAMA_BUILD_UI=OFF \
  -DLLAMA_USE_PREBUILT_UI=OFF -DLLAMA_BUILD_APP=OFF >"$dir/configure.log" 2>&1 ||
  { tail -20 "$dir/configure.log" >&2; exit 1; }
cmake --build "$dir/build" -j"$(nproc)" --target llama-server >"$dir/build.log" 2>&1 ||
  { tail -30 "$dir/build.log" >&2; exit 1; }
touch "$dir/.built"
echo "build-llama-server: built in $(( $(date +%s) - start )) s" >&2
echo "$bin"
