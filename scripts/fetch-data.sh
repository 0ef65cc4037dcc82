#!/usr/bin/env bash
# Fetches the real test data sets of data/README.md from their public origins and verifies them against
# data/SHA256SUMS.
#
#   bash scripts/fetch-data.sh [DIR]            download into DIR (default: $NEVSTEREO_DATA, else
#                                               ${XDG_CACHE_HOME:-~/.cache}/nevstereo/data), then verify
#   bash scripts/fetch-data.sh --verify-only DIR  only verify an existing folder (exit 1 on a missing or
#                                               changed file)
#
# Then run the tests with NEVSTEREO_DATA=DIR. Files already present with the right checksum are not downloaded
# again. Needs curl (or wget) and sha256sum; python3 with numpy for the one converted file (disp0GT.pfm).
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
SUMS="$ROOT/data/SHA256SUMS"

usage() { sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; }

# Public origin of each data set: "local prefix|base URL" (the path below the prefix is the same at the origin).
SKIMAGE="https://raw.githubusercontent.com/scikit-image/scikit-image/v0.24.0/skimage/data"
OPENCV="https://raw.githubusercontent.com/opencv/opencv/4.x/samples/data"
GTSFM="https://raw.githubusercontent.com/borglab/gtsfm/master/tests/data"
BUNDLER="https://raw.githubusercontent.com/snavely/bundler_sfm/master/examples"
OPEN3D="https://raw.githubusercontent.com/isl-org/Open3D/v0.13.0/examples/test_data"
NERFSTUDIO="https://raw.githubusercontent.com/nerfstudio-project/nerfstudio/main/tests/data"
ORIGINS=(
  "stereo/motorcycle/|$SKIMAGE/"
  "stereo/aloe/|$OPENCV/"
  "multiview/lund_door/|$GTSFM/set1_lund_door/"
  "multiview/kermit/|$BUNDLER/kermit/"
  "rgbd/open3d_rgbd/RGBD/|$OPEN3D/RGBD/"
  "rgbd/open3d_rgbd/|$OPEN3D/"
  "formats/mobilebrick/|$GTSFM/mobilebrick/"
  "formats/astrovision/|$GTSFM/astrovision/test_2011212_opnav_022/"
  "formats/tanks_and_temples_barn/|$GTSFM/tanks_and_temples_barn/"
  "formats/blender_lego_tiny/|$NERFSTUDIO/lego_test/"
)

# Checks every file of SHA256SUMS in $1; prints one line per bad file and a summary; status 1 when any is bad.
verify() {
  local dir="$1" bad=0 n=0 hash rel got
  if [ ! -d "$dir" ]; then
    echo "fetch-data: $dir is not a folder" >&2
    return 1
  fi
  while read -r hash rel; do
    [ -n "$hash" ] || continue
    n=$((n + 1))
    if [ ! -f "$dir/$rel" ]; then
      echo "MISSING  $rel"
      bad=$((bad + 1))
      continue
    fi
    got="$(sha256sum "$dir/$rel" | cut -d' ' -f1)"
    if [ "$got" != "$hash" ]; then
      echo "CHANGED  $rel (sha256 $got, expected $hash)"
      bad=$((bad + 1))
    fi
  done < "$SUMS"
  if [ "$bad" -gt 0 ]; then
    echo "fetch-data: $bad of $n files in $dir are missing or differ from data/SHA256SUMS"
    return 1
  fi
  echo "fetch-data: all $n files in $dir match data/SHA256SUMS"
}

download() { # url dest
  mkdir -p "$(dirname "$2")"
  if command -v curl >/dev/null 2>&1; then
    curl -fsSL --retry 3 -o "$2.part" "$1"
  else
    wget -q -O "$2.part" "$1"
  fi
  mv "$2.part" "$2"
}

# The files that are not stored as they are at their origin.
derive() { # rel dest
  case "$1" in
    stereo/motorcycle/disp0GT.pfm)
      # scikit-image's motorcycle_disp.npz (float32, 741x500, inf = unknown) written as little-endian PFM
      download "$SKIMAGE/motorcycle_disp.npz" "$2.npz"
      python3 - "$2.npz" "$2" <<'PY'
import sys
import numpy as np
a = np.load(sys.argv[1])["arr_0"].astype("<f4")
h, w = a.shape
with open(sys.argv[2], "wb") as f:
    f.write(b"Pf\n%d %d\n-1.0\n" % (w, h))
    f.write(np.flipud(a).tobytes())
PY
      rm -f "$2.npz"
      return 0 ;;
    stereo/motorcycle/calib.txt)
      # Middlebury 2014 Motorcycle's calib.txt at the quarter size of scikit-image's images
      printf '%s\n' 'cam0=[994.978 0 311.193; 0 994.978 254.877; 0 0 1]' \
        'cam1=[994.978 0 342.279; 0 994.978 254.877; 0 0 1]' 'doffs=31.086' 'baseline=193.001' \
        'width=741' 'height=500' 'ndisp=70' > "$2"
      return 0 ;;
  esac
  return 1
}

url_of() { # rel
  local o
  for o in "${ORIGINS[@]}"; do
    if [[ "$1" == "${o%%|*}"* ]]; then
      echo "${o#*|}${1#"${o%%|*}"}"
      return 0
    fi
  done
  return 1
}

fetch() { # dir
  local dir="$1" hash rel url
  mkdir -p "$dir"
  while read -r hash rel; do
    [ -n "$hash" ] || continue
    if [ -f "$dir/$rel" ] && [ "$(sha256sum "$dir/$rel" | cut -d' ' -f1)" = "$hash" ]; then
      continue
    fi
    mkdir -p "$(dirname "$dir/$rel")"
    if derive "$rel" "$dir/$rel"; then
      echo "made     $rel"
      continue
    fi
    url="$(url_of "$rel")" || { echo "fetch-data: no origin known for $rel" >&2; return 1; }
    echo "fetching $rel"
    download "$url" "$dir/$rel" || { echo "fetch-data: downloading $url failed" >&2; return 1; }
  done < "$SUMS"
  verify "$dir"
}

case "${1:-}" in
  -h|--help) usage ;;
  --verify-only)
    [ $# -eq 2 ] || { echo "usage: bash scripts/fetch-data.sh --verify-only DIR" >&2; exit 2; }
    verify "$2" ;;
  -*) echo "fetch-data: unknown option $1" >&2; usage >&2; exit 2 ;;
  *)
    DEST="${1:-${NEVSTEREO_DATA:-${XDG_CACHE_HOME:-$HOME/.cache}/nevstereo/data}}"
    fetch "$DEST"
    echo "run the tests with: NEVSTEREO_DATA=$DEST cargo test --release --workspace" ;;
esac
