#!/usr/bin/env bash
# DensePV against InLoc's own code on a building the committed fixture never saw: the tiny preset
# generated with another seed, exported to the InLoc layout, scored by InLoc_demo under Octave
# (run_densepv.sh), then put through every stage and compared candidate by candidate by the
# ignored test densepv_equals_inlocs_own_on_another_export in tests/inloc.rs (same scores within
# 1e-4 relative, same rendered pixel counts, no score where InLoc has none, same top-1 per query).
#
#   tools/inloc_reference/check_unseen.sh INLOC_DEMO SEED [WORK]
#
# INLOC_DEMO  a checkout of InLoc_demo (see README.md); SEED  the tiny preset's seed (the fixture
# was made with the shipped 7); WORK  the folder for everything it writes (default: a new one
# under /tmp, removed at the end unless KEEP_WORK is set). Needs release binaries in BIN (default
# target/release) and Octave as run_densepv.sh does.
set -euo pipefail
[ $# -ge 2 ] && [ $# -le 3 ] || { sed -n '2,15p' "$0" >&2; exit 2; }
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
INLOC_DEMO=$1; SEED=$2
BIN=${BIN:-$ROOT/target/release}
[ -x "$BIN/rp-synth" ] || { echo "check_unseen.sh: no binaries in $BIN (cargo build --release --bins)" >&2; exit 1; }
if [ $# -eq 3 ]; then W=$3; mkdir -p "$W"; else
  W=$(mktemp -d /tmp/rp-unseen.XXXXXX)
  [ -n "${KEEP_WORK:-}" ] || trap 'rm -rf "$W"' EXIT
fi
ln -sfn "$ROOT/data" "$W/data" # the configs' relative paths name the package's data files

# The shipped config with the tiny preset's seed changed, beside the data link.
python3 - "$ROOT/pipeline.toml" "$W/native.toml" "$SEED" <<'EOF'
import re, sys
src, dst, seed = sys.argv[1], sys.argv[2], int(sys.argv[3])
text, n = re.subn(r'^(\[synth\.tiny\]\nseed = )\d+$', rf'\g<1>{seed}', open(src).read(), count=1, flags=re.M)
if n != 1:
    sys.exit(f"check_unseen.sh: {src}: no [synth.tiny] seed line")
open(dst, "w").write(text)
EOF

say() { echo "check_unseen: $*" >&2; }
say "tiny preset, seed $SEED, into $W/native; InLoc layout in $W/inloc"
"$BIN/rp-synth" --config "$W/native.toml" --preset tiny --out "$W/native" >/dev/null
"$BIN/rp-export" layout --dataset "$W/native" --out "$W/inloc" >/dev/null
say "InLoc_demo's DensePV under Octave (about a second per candidate)"
"$ROOT/tools/inloc_reference/run_densepv.sh" "$INLOC_DEMO" "$W/inloc" "$W/inloc/candidates.mat" "$W/inloc_densepv.csv"
say "the project's DensePV of the same export (every stage, as tests/inloc.rs runs them), compared"
cd "$ROOT"
RP_REFERENCE_CSV="$W/inloc_densepv.csv" RP_REFERENCE_EXPORT="$W/inloc" \
  cargo test -q --test inloc densepv_equals_inlocs_own_on_another_export -- --ignored --nocapture
