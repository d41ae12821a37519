#!/usr/bin/env bash
# Lays out the IKEA-Manual dataset in the official layout under DEST (default ./rar-data):
#   DEST/main_data.json  DEST/parts/<Category>/<name>/NN.obj  DEST/pdfs/<Category>/<name>/K.pdf
# From ../shared/ikea-manual when it exists (links main_data.json and pdfs/, unpacks
# parts.tar.xz); otherwise downloads the official archive and checks it.
# Re-running does nothing when the data is already there.
set -euo pipefail

here=$(cd "$(dirname "$0")/.." && pwd)
dest=${1:-${RAR_DATA:-$here/rar-data}}
shared=${RAR_SHARED_DATA:-$here/../shared/ikea-manual}
official_url=https://download.cs.stanford.edu/viscam/ikea_manual/dataset.zip

complete() {
  [ -f "$dest/main_data.json" ] && [ -d "$dest/pdfs" ] && [ -f "$dest/parts/.unpacked" -o -f "$dest/parts/.official" ]
}

if complete; then
  echo "fetch-data: $dest is ready"
  exit 0
fi
mkdir -p "$dest"

if [ -f "$shared/main_data.json" ]; then
  shared=$(cd "$shared" && pwd)
  echo "fetch-data: laying out $dest from $shared"
  ln -sfn "$shared/main_data.json" "$dest/main_data.json"
  ln -sfn "$shared/pdfs" "$dest/pdfs"
  [ -f "$shared/MISSING_PARTS.txt" ] && ln -sfn "$shared/MISSING_PARTS.txt" "$dest/MISSING_PARTS.txt"
  rm -rf "$dest/parts.tmp" && mkdir -p "$dest/parts.tmp"
  tar -xJf "$shared/parts.tar.xz" -C "$dest/parts.tmp"
  rm -rf "$dest/parts" && mv "$dest/parts.tmp/parts" "$dest/parts" && rmdir "$dest/parts.tmp"
  touch "$dest/parts/.unpacked"
else
  echo "fetch-data: $shared not found; downloading the official archive $official_url"
  command -v curl >/dev/null && command -v unzip >/dev/null || {
    echo "fetch-data: needs curl and unzip" >&2; exit 1; }
  zip="$dest/dataset.zip"
  curl -fL --retry 3 -o "$zip.part" "$official_url"
  mv "$zip.part" "$zip"
  unzip -tq "$zip" >/dev/null || { echo "fetch-data: $zip is corrupt" >&2; exit 1; }
  tmp="$dest/unzip.tmp"; rm -rf "$tmp"; mkdir -p "$tmp"; unzip -q "$zip" -d "$tmp"
  src=$(dirname "$(find "$tmp" -name main_data.json | head -n1)")
  [ -f "$src/main_data.json" ] && [ -d "$src/parts" ] && [ -d "$src/pdfs" ] || {
    echo "fetch-data: the archive lacks main_data.json, parts/ or pdfs/" >&2; exit 1; }
  mv "$src/main_data.json" "$src/parts" "$src/pdfs" "$dest/"
  rm -rf "$tmp" "$zip"
  touch "$dest/parts/.official"
fi
echo "fetch-data: $dest ready ($(find -L "$dest/parts" -name '*.obj' | wc -l) meshes, $(find -L "$dest/pdfs" -name '*.pdf' | wc -l) manuals)"
