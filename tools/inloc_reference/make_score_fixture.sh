#!/usr/bin/env bash
# Copies a deterministic subset of a reference DensePV run (run_densepv.sh with DUMP_DIR) into
# crates/score/tests/data/inloc_reference/: every row of the scores CSV, and the images (shrunk
# photo, render, mask) of every EVERY-th candidate that InLoc scored, for
# crates/score/tests/inloc_reference.rs.
#
#   tools/inloc_reference/make_score_fixture.sh SCORES_CSV DUMP_DIR [EVERY=6]
set -euo pipefail
[ $# -ge 2 ] || { sed -n '2,7p' "$0" >&2; exit 2; }
csv="$1"; dump="$2"; every="${3:-6}"
out="$(cd "$(dirname "$0")/../.." && pwd)/crates/score/tests/data/inloc_reference"
rm -rf "$out"; mkdir -p "$out"
cp "$csv" "$out/scores.csv"
stem() { basename "$1" | sed 's/\.[^.]*$//'; }
n=0
tail -n +2 "$csv" | while IFS=, read -r q db status _; do
  [ "$status" = ok ] || continue
  n=$((n + 1))
  [ $(((n - 1) % every)) -eq 0 ] || continue
  qs="$(stem "$q")"; ds="$(stem "$db")"
  cp "$dump/$qs.query.png" "$out/"
  cp "$dump/${qs}__$ds.render.png" "$dump/${qs}__$ds.mask.png" "$out/"
done
echo "make_score_fixture.sh: $(ls "$out"/*.render.png | wc -l) candidates, $(du -sh "$out" | cut -f1) -> $out"
