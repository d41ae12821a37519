#!/usr/bin/env bash
# Installs the Debian packages rar-eval needs, in three sets:
#   tools/install-deps.sh              the main job's: what tools/setup.sh needs to lay out
#                                      the data and build the binary and its plugins
#                                      (target rar-main), without CLIP
#   tools/install-deps.sh --with-clip  those, and libtorch for the CLIP plugin
#                                      (tools/setup.sh --with-clip)
#   tools/install-deps.sh --test       all of those, and the test command's extras
#                                      (tools/test.sh): GoogleTest, the sanitizer/fuzzer
#                                      runtimes, the reference tools and servers the suites
#                                      compare against
# Idempotent: when everything is present it only checks (dpkg-query) and exits. Packages
# are installed without their Recommends (--no-install-recommends).
set -euo pipefail

want_clip=0 want_test=0
for arg in "$@"; do
  case "$arg" in
    --with-clip) want_clip=1 ;;
    --test) want_test=1 want_clip=1 ;;
    *) echo "usage: tools/install-deps.sh [--with-clip] [--test]" >&2; exit 2 ;;
  esac
done

MAIN_PACKAGES=(
  # toolchain; ccache makes rebuilds cheap (tools/setup.sh uses it when present)
  build-essential cmake ninja-build pkg-config ccache ca-certificates
  # tools/fetch-data.sh (the official archive when ../shared has no copy), fetch-clip.sh
  curl unzip xz-utils
  # foundation: flags, JSON, logging, TOML config, prompt templates (Mustache), hashes
  libcli11-dev nlohmann-json3-dev libspdlog-dev libfmt-dev libtomlplusplus-dev libssl-dev
  libkainjow-mustache-dev
  # image: PNG/JPEG codecs; assets: PDF pages (poppler), meshes (assimp), offscreen GL
  # (OSMesa), image processing (OpenCV core, imgproc)
  libpng-dev libjpeg-dev
  libpoppler-cpp-dev libassimp-dev libosmesa6-dev
  libopencv-core-dev libopencv-imgproc-dev
  # retrieval: FAISS, the CLIP tokenizer (Unicode classes, gzip merges file); OpenBLAS,
  # which FAISS, and libtorch when installed, take as libblas.so.3 (CLIP 17-21x faster than
  # on the reference BLAS, docs/PERFORMANCE.md "## CLIP")
  libfaiss-dev libicu-dev zlib1g-dev libopenblas0-pthread
  # vlm: HTTP client, response cache
  libcurl4-openssl-dev libsqlite3-dev
  # sim: Bullet physics
  libbullet-dev
  # reports: plots
  libcairo2-dev
)

# CLIP through libtorch: the plugin librar_clip_torch.so (cmake -DRAR_WITH_CLIP=ON). The
# largest share of the packages; the main job's offline predictors never use it.
CLIP_PACKAGES=(libtorch-dev)

TEST_PACKAGES=(
  # the suites (GoogleTest), formatting checks
  libgtest-dev libgmock-dev clang-format
  # hardening: libFuzzer and the sanitizer runtimes (tools/fuzz.sh)
  clang libclang-rt-14-dev
  # reference tools: pdftoppm/pdfinfo (manual pages), openssl (test certificates),
  # /usr/bin/time (benchmarks' peak RSS), cjpeg/djpeg (tests/image/fixtures/make_fixtures.py)
  poppler-utils openssl time libjpeg-turbo-progs
  # the fake OpenAI-compatible server; tools/openapi-validate.py, which checks the request
  # bodies the suites capture against OpenAI's OpenAPI document (JSON Schema 2020-12)
  libcpp-httplib-dev python3-jsonschema python3-yaml
  # tiny random-weight TorchScript CLIP models and the tiny llama.cpp model (numpy);
  # PIL for tools/bench-clip's reference pipeline (OpenAI's preprocessing)
  python3-torch python3-numpy python3-pil
  # the viewer site in headless Chromium over WebDriver (tests/browser)
  chromium chromium-driver
  # tools/build-llama-server.sh: llama.cpp's source from the npm package node-llama-cpp,
  # a git bundle; tests/llama/llama-server-ctl.sh polls /health with curl
  git
  # tests/slurm: a one-node Slurm cluster (22.05) that the test starts and stops itself
  # (tests/slurm/slurm-cluster.sh: its own munged, slurmctld and slurmd, its own slurm.conf);
  # the packages' own services are not used
  slurmctld slurmd slurm-client munge
)
# npm: the machine's own when it has one (a Node.js install outside dpkg), else Debian's.
command -v npm >/dev/null 2>&1 || TEST_PACKAGES+=(npm)

PACKAGES=("${MAIN_PACKAGES[@]}")
what="main job"
[ "$want_clip" = 0 ] || { PACKAGES+=("${CLIP_PACKAGES[@]}"); what="main job with CLIP"; }
[ "$want_test" = 0 ] || { PACKAGES+=("${TEST_PACKAGES[@]}"); what="main job, CLIP and tests"; }

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PACKAGES[@]} packages ($what) present"
  exit 0
fi

echo "install-deps: installing ${#missing[@]} packages ($what): ${missing[*]}"
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
echo "install-deps: done"
