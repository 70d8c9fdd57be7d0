#!/usr/bin/env bash
# Runs InLoc's own DensePV (InLoc_demo's ht_top10_densePV_localization.m and the functions it
# calls, unmodified) under Octave on a dataset in the InLoc layout and writes every candidate's
# score as CSV: the reference the project's DensePV is tested against (tests/inloc_reference.rs).
#
#   tools/inloc_reference/run_densepv.sh INLOC_DEMO DATASET IMGLIST OUT_CSV [DUMP_DIR]
#
# INLOC_DEMO  a checkout of InLoc_demo (only read; nothing of it is copied into the project)
# DATASET     the InLoc-layout root (e.g. `rp-export layout` of the tiny preset)
# IMGLIST     the DensePE ImgList .mat the reference reranks (variable ImgList)
# OUT_CSV     where the scores go (query,db,status,score,mask_pixels,query_width,query_height;
#             status ok, or no_point / no_frame where InLoc's code stops with an error)
# DUMP_DIR    optional: the images each candidate was scored on, as PNG (<query>.query.png,
#             <query>__<cut-out>.render.png and .mask.png)
#
# Needs Octave with the image and VLFeat packages (Debian: apt-get install -y octave
# octave-image octave-vlfeat). Takes about a second per candidate at 128 x 96.
set -euo pipefail
[ $# -eq 4 ] || [ $# -eq 5 ] || { sed -n '2,18p' "$0" >&2; exit 2; }
here="$(cd "$(dirname "$0")" && pwd)"
inloc_demo="$(cd "$1" && pwd)"
data_dir="$(cd "$2" && pwd)"
imglist="$(cd "$(dirname "$3")" && pwd)/$(basename "$3")"
out_csv="$4"
dump_dir=""
if [ $# -eq 5 ]; then mkdir -p "$5" && dump_dir="$(cd "$5" && pwd)"; fi
command -v octave-cli >/dev/null || { echo "run_densepv.sh: octave-cli not found" >&2; exit 1; }
[ -f "$inloc_demo/ht_top10_densePV_localization.m" ] ||
  { echo "run_densepv.sh: $inloc_demo has no ht_top10_densePV_localization.m" >&2; exit 1; }
[ -f "$imglist" ] || { echo "run_densepv.sh: $imglist: no such file" >&2; exit 1; }

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
mkdir -p "$(dirname "$out_csv")"
tmp_csv="$work/scores.csv"
octave-cli --no-gui --quiet --eval "
  inloc_demo = '$inloc_demo'; data_dir = '$data_dir'; imglist = '$imglist';
  out_dir = '$work/outputs'; scores_csv = '$tmp_csv'; shim_dir = '$here/shim'; dump_dir = '$dump_dir';
  addpath('$inloc_demo'); addpath('$here');
  densepv;" >"$work/octave.log" 2>&1 || { tail -n 30 "$work/octave.log" >&2; exit 1; }
mv "$tmp_csv" "$out_csv"
echo "run_densepv.sh: $(($(wc -l <"$out_csv") - 1)) candidates -> $out_csv"
