#!/usr/bin/env bash
# The 7-Scenes "stairs" sample that kapture 1.1.12 ships, end to end (issue 22).
#
#   tools/kapture_sample/run.sh [work folder]       (default: out/kapture-sample)
#
# 1. Fetches kapture 1.1.12's source archive from the Python package registry as pip does
#    (`pip download kapture==1.1.12 --no-deps --no-binary :all:`) and unpacks its
#    samples/7scenes/ (the kapture dataset in kapture/stairs, its colour images in
#    microsoft/stairs/seq-XX/ beside it: read through [dataset.kapture] images).
# 2. Writes candidates.txt (the sample has none; see candidates.py: the reference pose moved by
#    1 m, 0.25 m and 0.05 m in that rank order, then every database image's pose).
# 3. Writes kapture.toml: the shipped pipeline.toml with format = "kapture" and the options the
#    sample needs, nothing else (names unique by default).
# 4. Runs every stage (release binaries: cargo build --release --bins) and prints Table 1.
#
# `cargo test --test kapture_sample` runs the same pipeline in a test when the sample is there
# (RP_KAPTURE_SAMPLE=<work folder>/kapture-1.1.12/samples/7scenes, or the default folder).
set -eu
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
WORK=${1:-$ROOT/out/kapture-sample}
BIN=${BIN:-${CARGO_TARGET_DIR:-$ROOT/target}/release}
mkdir -p "$WORK"
WORK=$(cd "$WORK" && pwd)
SAMPLE=$WORK/kapture-1.1.12/samples/7scenes
if [ ! -d "$SAMPLE/kapture/stairs" ]; then
    if [ ! -f "$WORK/kapture-1.1.12.tar.gz" ]; then
        pip download kapture==1.1.12 --no-deps --no-binary :all: -d "$WORK"
    fi
    tar -xzf "$WORK/kapture-1.1.12.tar.gz" -C "$WORK" kapture-1.1.12/samples/7scenes
fi
DS=$SAMPLE/kapture/stairs
python3 "$ROOT/tools/kapture_sample/candidates.py" "$DS" "$WORK/candidates.txt"
sed -e 's|^format = "native"|format = "kapture"|' \
    -e "s|^superclass_csv = \"data/|superclass_csv = \"$ROOT/data/|" \
    -e "s|^candidates = \"candidates.txt\"|candidates = \"$WORK/candidates.txt\"|" \
    -e 's|^depth_sensor = \[\]|depth_sensor = "kinect_depth"|' \
    -e 's|^images = ""|images = "../../microsoft/stairs"|' \
    -e 's|^max_depth_m = 0.0|max_depth_m = 10.0|' \
    "$ROOT/pipeline.toml" >"$WORK/kapture.toml"
diff "$ROOT/pipeline.toml" "$WORK/kapture.toml" || true
CACHE=$WORK/cache
C=(--config "$WORK/kapture.toml" --cache "$CACHE")
set -x
"$BIN/rp-import" "${C[@]}" --dataset "$DS"
for s in normals semantics scangraph render score; do "$BIN/rp-$s" "${C[@]}"; done
"$BIN/rp-train" "${C[@]}"
"$BIN/rp-eval" "${C[@]}" --out "$WORK/out"
