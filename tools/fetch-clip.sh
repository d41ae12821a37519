#!/usr/bin/env bash
# Puts what the CLIP retriever needs under DEST (default $RAR_CLIP_DIR, else ./rar-clip):
#   DEST/bpe_simple_vocab_16e6.txt.gz  CLIP's BPE merges (copied from ../shared/clip when
#                                      present, else downloaded from github openai/CLIP)
#   DEST/ViT-B-32.pt                   OpenAI's TorchScript ViT-B/32 checkpoint (~338 MB)
# Both are checked against their SHA-256 (the checkpoint's is the long segment of its URL).
# rar-eval finds them there, or through $RAR_CLIP_VOCAB / $RAR_CLIP_MODEL or the flags
# --clip-vocab / --clip-model.
#   tools/fetch-clip.sh [--vocab-only] [DEST]
# --vocab-only skips the checkpoint (machines that cannot reach openaipublic). Re-running
# does nothing for files already present with the right hash.
set -euo pipefail

here=$(cd "$(dirname "$0")/.." && pwd)
vocab_only=0
if [ "${1:-}" = "--vocab-only" ]; then vocab_only=1; shift; fi
dest=${1:-${RAR_CLIP_DIR:-$here/rar-clip}}
shared=${RAR_SHARED_CLIP:-$here/../shared/clip}

vocab_name=bpe_simple_vocab_16e6.txt.gz
vocab_sha=924691ac288e54409236115652ad4aa250f48203de50a9e4722a6ecd48d6804a
vocab_url=https://github.com/openai/CLIP/raw/main/clip/$vocab_name
model_sha=40d365715913c9da98579312b702a82c18be219cc2a73407c4526f58eba950af
model_url=https://openaipublic.azureedge.net/clip/models/$model_sha/ViT-B-32.pt

has_sha() { [ -f "$1" ] && [ "$(sha256sum "$1" | cut -d' ' -f1)" = "$2" ]; }

# fetch FILE SHA URL: downloads to FILE.part, checks, then renames into place.
fetch() {
  local file=$1 sha=$2 url=$3
  echo "fetch-clip: downloading $url"
  if ! curl -fsSL --retry 2 --connect-timeout 20 -o "$file.part" "$url"; then
    rm -f "$file.part"
    echo "fetch-clip: cannot download $url (no network access to it from here?)" >&2
    return 1
  fi
  if ! has_sha "$file.part" "$sha"; then
    echo "fetch-clip: $url has SHA-256 $(sha256sum "$file.part" | cut -d' ' -f1), expected $sha" >&2
    rm -f "$file.part"
    return 1
  fi
  mv "$file.part" "$file"
}

mkdir -p "$dest"
if has_sha "$dest/$vocab_name" "$vocab_sha"; then
  echo "fetch-clip: $dest/$vocab_name is ready"
elif has_sha "$shared/$vocab_name" "$vocab_sha"; then
  cp "$shared/$vocab_name" "$dest/$vocab_name"
  echo "fetch-clip: copied $vocab_name from $shared"
else
  fetch "$dest/$vocab_name" "$vocab_sha" "$vocab_url"
fi

[ "$vocab_only" = 1 ] && exit 0
if has_sha "$dest/ViT-B-32.pt" "$model_sha"; then
  echo "fetch-clip: $dest/ViT-B-32.pt is ready"
else
  fetch "$dest/ViT-B-32.pt" "$model_sha" "$model_url"
  echo "fetch-clip: $dest/ViT-B-32.pt ready (SHA-256 checked)"
fi
