#!/usr/bin/env bash
# Installs every Debian package rar-eval's build, tests and benchmarks need.
# Idempotent: when everything is present it only checks (dpkg-query) and exits.
set -euo pipefail

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build pkg-config git ca-certificates xz-utils clang-format
  # hardening: libFuzzer and the sanitizer runtimes (tools/fuzz.sh)
  clang libclang-rt-14-dev
  # foundation: flags, JSON, logging, tests, prompt templates (Mustache)
  libcli11-dev nlohmann-json3-dev libspdlog-dev libfmt-dev libgtest-dev libgmock-dev
  libtomlplusplus-dev libssl-dev openssl libkainjow-mustache-dev
  # assets: PDF pages (poppler), meshes (assimp), offscreen GL (OSMesa), images (OpenCV)
  libpoppler-cpp-dev poppler-utils libassimp-dev libosmesa6-dev libglu1-mesa-dev
  libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev
  # retrieval: CLIP through libtorch, FAISS; python3-torch writes tiny TorchScript test models
  libtorch-dev libfaiss-dev python3-torch python3-numpy
  # retrieval: CLIP tokenizer (Unicode classes, gzip merges file)
  libicu-dev zlib1g-dev
  # vlm: HTTP client, response cache, fake server for tests
  libcurl4-openssl-dev libsqlite3-dev libcpp-httplib-dev
  # sim: Bullet physics
  libbullet-dev
  # reports: plots
  libcairo2-dev
  # tests against a real llama.cpp llama-server (tools/build-llama-server.sh fetches its
  # source with npm; tests/llama/llama-server-ctl.sh polls its /health with curl)
  curl
)
# npm: the machine's own when it has one (a Node.js install outside dpkg), else Debian's.
command -v npm >/dev/null 2>&1 || PACKAGES+=(npm)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

echo "install-deps: installing ${#missing[@]} packages: ${missing[*]}"
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
echo "install-deps: done"
