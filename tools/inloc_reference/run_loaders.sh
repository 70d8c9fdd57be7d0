#!/usr/bin/env bash
# Runs InLoc's own dataset loaders (InLoc_demo's load_WUSTL_transformation.m,
# parse_WUSTL_cutoutname.m + P_db.m, the ImgList reading of ht_top10_densePV_localization.m and
# the query preparation of parfor_densePV.m, unmodified) under Octave on a dataset in the InLoc
# layout and writes every pose and query camera they derive: the golden numbers of
# crates/inloc/tests/data/reference/ (checked without Octave by crates/inloc/tests/reference.rs).
#
#   tools/inloc_reference/run_loaders.sh INLOC_DEMO DATASET IMGLIST OUT_DIR
#
# INLOC_DEMO  a checkout of InLoc_demo (only read; nothing of it is copied into the project), e.g.
#             git -C <bare repo> archive HEAD | tar -x -C /tmp/inloc_demo
# DATASET     the InLoc-layout root (`rp-export layout` of the tiny preset)
# IMGLIST     the ImgList .mat (variable ImgList), e.g. DATASET/candidates.mat
# OUT_DIR     gets alignments.txt, cutouts.txt, imglist.txt, queries.txt and shrunk/<query>.png
#             (each query after InLoc's imresize(I, 1/8))
#
# Needs Octave with the image package. To refresh the fixtures of the tiny preset:
#   target/release/rp-synth --config pipeline.toml --preset tiny --out /tmp/tiny
#   target/release/rp-export layout --dataset /tmp/tiny --out /tmp/tiny-inloc
#   tools/inloc_reference/run_loaders.sh /tmp/inloc_demo /tmp/tiny-inloc /tmp/tiny-inloc/candidates.mat \
#       crates/inloc/tests/data/reference && rm -r crates/inloc/tests/data/reference/shrunk
set -euo pipefail
[ $# -eq 4 ] || { sed -n '2,21p' "$0" >&2; exit 2; }
here="$(cd "$(dirname "$0")" && pwd)"
inloc_demo="$(cd "$1" && pwd)"
data_dir="$(cd "$2" && pwd)"
imglist="$(cd "$(dirname "$3")" && pwd)/$(basename "$3")"
out_dir="$4"
command -v octave-cli >/dev/null || { echo "run_loaders.sh: octave-cli not found" >&2; exit 1; }
[ -f "$inloc_demo/functions/wustl_function/P_db.m" ] ||
  { echo "run_loaders.sh: $inloc_demo has no functions/wustl_function/P_db.m" >&2; exit 1; }
[ -f "$imglist" ] || { echo "run_loaders.sh: $imglist: no such file" >&2; exit 1; }
mkdir -p "$out_dir/shrunk"
out_dir="$(cd "$out_dir" && pwd)"
log="$(mktemp)"
trap 'rm -f "$log"' EXIT
octave-cli --no-gui --quiet --eval "
  inloc_demo = '$inloc_demo'; data_dir = '$data_dir'; imglist = '$imglist'; out_dir = '$out_dir';
  addpath('$here');
  loaders;" >"$log" 2>&1 || { tail -n 30 "$log" >&2; exit 1; }
echo "run_loaders.sh: $(($(wc -l <"$out_dir/alignments.txt") - 1)) alignments, $(($(wc -l <"$out_dir/cutouts.txt") - 1)) cut-outs, $(($(wc -l <"$out_dir/imglist.txt") - 1)) candidates, $(($(wc -l <"$out_dir/queries.txt") - 1)) queries -> $out_dir"
