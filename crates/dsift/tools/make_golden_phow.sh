#!/usr/bin/env bash
# Regenerates the vl_phow fixtures crates/dsift/tests/data/*.phow by running vl_phow itself.
# Needs Octave with VLFeat's toolbox on its path (Debian: apt-get install -y octave-cli
# octave-vlfeat, VLFeat 0.9.21). The test images (tests/data/*.pgm) come from make_golden.sh.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="$(cd "$here/../tests/data" && pwd)"
cd "$here"
octave-cli -q --no-gui --eval "phow_golden('$out')"
ls -l "$out"/*.phow
