#!/usr/bin/env bash
# rp-predict (tract) against onnxruntime on the b0-size SegFormer graph, in one run: makes a venv
# with onnx, numpy and onnxruntime, writes the graph (make_models.py --full-b0), builds the
# predict_bench example in release and runs tools/speed.py, which alternates the two round by
# round and prints the table of crates/predict/README.md.
#
#   crates/predict/tools/speed.sh [speed.py options, e.g. --rounds 5 --reps 3]
#
# Environment: VENV (default /tmp/predict-venv), MODEL (default /tmp/segformer_b0_random.onnx),
# CARGO_TARGET_DIR (default target).
set -euo pipefail
cd "$(dirname "$0")/../../.."
VENV=${VENV:-/tmp/predict-venv}
MODEL=${MODEL:-/tmp/segformer_b0_random.onnx}
TARGET=${CARGO_TARGET_DIR:-target}

if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c 'import onnx, numpy, onnxruntime' 2>/dev/null; then
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q onnx numpy onnxruntime
fi
if [ ! -s "$MODEL" ]; then
    "$VENV/bin/python" crates/predict/tools/make_models.py --no-fixtures --full-b0 "$MODEL"
fi
CARGO_INCREMENTAL=${CARGO_INCREMENTAL:-0} cargo build --release -q -p rp-predict --features onnx --example predict_bench
echo "onnxruntime $("$VENV/bin/python" -c 'import onnxruntime; print(onnxruntime.__version__)'), $(grep -A1 '^name = "tract-onnx"' Cargo.lock | sed -n 's/version = "\(.*\)"/tract \1/p'), $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg)"
exec "$VENV/bin/python" crates/predict/tools/speed.py --bench "$TARGET/release/examples/predict_bench" --model "$MODEL" "$@"
