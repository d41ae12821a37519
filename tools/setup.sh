#!/usr/bin/env bash
# Sets up rar-eval on a fresh Debian 12 machine: installs the Debian packages, lays out the
# dataset under ./rar-data, and builds ./build/rar-eval. Each step is skipped when done.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install-deps.sh
bash tools/fetch-data.sh
bash tools/fetch-clip.sh --vocab-only  # the CLIP tokenizer vocabulary (no weights)
if [ ! -f build/build.ninja ]; then
  cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo
fi
cmake --build build -j"$(nproc)"
