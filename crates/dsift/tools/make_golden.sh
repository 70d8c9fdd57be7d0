#!/usr/bin/env bash
# Regenerates crates/dsift/tests/data/ from VLFeat 0.9.21.
# Needs gcc and VLFeat's headers and library (Debian: apt-get install -y libvlfeat-dev).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="$here/../tests/data"
mkdir -p "$out"
bin="$(mktemp -d)/vlfeat_golden"
gcc -O2 -std=c99 -Wall -o "$bin" "$here/vlfeat_golden.c" -lvl -lm
"$bin" "$out"
rm -f "$bin"
ls -l "$out"
