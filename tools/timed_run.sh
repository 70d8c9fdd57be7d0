#!/usr/bin/env bash
# Runs every stage on a built-in preset, one `/usr/bin/time -v` per stage, and records wall time,
# peak RSS and the cache's size after each stage (for issue 15's InLoc-scale measurements).
#   tools/timed_run.sh inloc /big/disk/inloc-run            # everything, from rp-synth
#   STAGES="render score train" tools/timed_run.sh inloc /big/disk/inloc-run   # resume
# Writes DIR/dataset, DIR/cache, DIR/logs/<stage>.err and DIR/logs/status. Needs release binaries
# (`cargo build --release --bins`; BIN=folder runs copies of them, so a rebuild does not change a
# run midway) and GNU time. SCAN_GRID="ROWS COLS" sets the preset's panorama grid (the density
# runs of issue 29: `SCAN_GRID="2048 4096" tools/timed_run.sh demo DIR` is the demo at 4x points);
# SCAN_CACHE_MB sets [run] scan_cache_mb (the inloc preset's merged renders need more than 3 GiB).
set -euo pipefail
preset=${1:?preset}; dir=${2:?output folder}
root=$(cd "$(dirname "$0")/.." && pwd)
bin=${BIN:-$root/target/release}
mkdir -p "$dir/logs"
config=$dir/pipeline.toml
sed "s/^preset = \"demo\"/preset = \"$preset\"/" "$root/pipeline.toml" > "$config"
if [ -n "${SCAN_GRID:-}" ]; then
  read -r rows cols <<< "$SCAN_GRID"
  # The two lines after [synth.<preset>.scans].
  awk -v t="[synth.$preset.scans]" -v r="$rows" -v c="$cols" '
    $0 == t { inside = 1; print; next }
    /^\[/ { inside = 0 }
    inside && /^rows = / { $0 = "rows = " r }
    inside && /^cols = / { $0 = "cols = " c }
    { print }' "$config" > "$config.tmp" && mv "$config.tmp" "$config"
  grep -A2 -F "[synth.$preset.scans]" "$config" | tail -2 | tr '\n' ' ' | grep -q "rows = $rows cols = $cols" ||
    { echo "SCAN_GRID: could not set [synth.$preset.scans] rows and cols in $config" >&2; exit 1; }
fi
if [ -n "${SCAN_CACHE_MB:-}" ]; then
  sed -i "s/^scan_cache_mb = .*/scan_cache_mb = $SCAN_CACHE_MB/" "$config"
  grep -q "^scan_cache_mb = $SCAN_CACHE_MB\$" "$config" ||
    { echo "SCAN_CACHE_MB: could not set [run] scan_cache_mb in $config" >&2; exit 1; }
fi
ln -sfn "$root/data" "$dir/data"
R=(--config "$config" --cache "$dir/cache")
for s in ${STAGES:-synth import predict normals semantics scangraph render score train eval}; do
  case $s in
    synth) args=(--config "$config" --preset "$preset" --out "$dir/dataset") ;;
    import) args=("${R[@]}" --dataset "$dir/dataset") ;;
    eval) args=("${R[@]}" --out "$dir/out") ;;
    *) args=("${R[@]}") ;;
  esac
  start=$(date +%s)
  if ! /usr/bin/time -v "$bin/rp-$s" "${args[@]}" > "$dir/logs/$s.out" 2> "$dir/logs/$s.err"; then
    echo "$s failed (see $dir/logs/$s.err)" | tee -a "$dir/logs/status"; exit 1
  fi
  rss=$(awk '/Maximum resident/ {print $NF}' "$dir/logs/$s.err")
  size=$(du -sb "$dir/cache" 2>/dev/null | cut -f1 || echo 0)
  echo "$s: $(( $(date +%s) - start )) s, peak RSS ${rss} kB, cache ${size:-0} bytes" | tee -a "$dir/logs/status"
done
echo "dataset $(du -sb "$dir/dataset" | cut -f1) bytes" | tee -a "$dir/logs/status"
