#!/bin/bash
# The sharded pipeline through a real (single-node) Slurm, compared with an unsharded run:
#   1. the preset (default tiny) unsharded, every stage in one process, into cache A;
#   2. the same through tools/slurm/submit.sh with N shards (default 3) into cache B, with one
#      render shard killed by scancel while it runs (its dependants are cancelled by Slurm), then
#      submit.sh run again, which resumes it;
#   3. `rp-inspect dump` of A and B (every head, fingerprint, blob hash and record) and the eval
#      outputs (table.csv, errors.csv) must be identical, byte for byte.
# Needs root (it installs and starts Slurm with up.sh, stops it with down.sh) and binaries
# in BIN (default target/release). Usage: tools/slurm/test.sh [PRESET] [N]; KILL=0 skips the
# cancelled shard (for timing: the sharded run's wall time and the merges' share are printed).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
cd "$ROOT"
PRESET=${1:-tiny}; N=${2:-3}
BIN=${BIN:-$ROOT/target/release}
case $BIN in /*) ;; *) BIN=$ROOT/$BIN ;; esac
[ -x "$BIN/rp-synth" ] || { echo "slurm-test: no binaries in $BIN (cargo build --release --bins)" >&2; exit 1; }
MADE_W=; [ -n "${W:-}" ] || { W=$(mktemp -d /tmp/rp-slurm-test.XXXXXX); MADE_W=1; }
export SLURM_DIR=${SLURM_DIR:-$W/slurm}
say() { echo "slurm-test: $*"; }

if ! command -v slurmctld >/dev/null; then
  say "installing slurm (slurmctld slurmd slurm-client munge)"
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y -q --no-install-recommends slurmctld slurmd slurm-client munge >/dev/null 2>&1 ||
    { apt-get update -q >/dev/null && apt-get install -y -q --no-install-recommends slurmctld slurmd slurm-client munge >/dev/null; }
fi
# Stop the daemons; then remove a work folder this script made (unless KEEP_WORK is set).
trap 'tools/slurm/down.sh; [ -n "${KEEP_WORK:-}" ] || [ -z "$MADE_W" ] || rm -rf "$W"' EXIT
tools/slurm/up.sh | tail -3
export SLURM_CONF=$SLURM_DIR/etc/slurm.conf

"$BIN/rp-synth" --config pipeline.toml --preset "$PRESET" --out "$W/dataset" >/dev/null 2>&1

say "unsharded run ($PRESET) into $W/plain"
t0=$SECONDS
"$BIN/rp-import" --config pipeline.toml --cache "$W/plain" --dataset "$W/dataset" 2>>"$W/plain.log"
for s in predict normals semantics scangraph render score train; do
  "$BIN/rp-$s" --config pipeline.toml --cache "$W/plain" 2>>"$W/plain.log" >/dev/null
done
"$BIN/rp-eval" --config pipeline.toml --cache "$W/plain" --out "$W/plain-out" >/dev/null 2>>"$W/plain.log"
say "unsharded: $((SECONDS - t0)) s"

say "sharded run, N = $N, through Slurm into $W/sharded"
SUBMIT=(tools/slurm/submit.sh --config pipeline.toml --cache "$W/sharded" --dataset "$W/dataset" --out "$W/sharded-out"
        --shards "$N" --bin "$BIN")
if [ "${KILL:-1}" = 0 ]; then
  t0=$SECONDS
  "${SUBMIT[@]}" --wait > "$W/submit2.txt" || { cat "$W/submit2.txt"; exit 1; }
  say "sharded run through Slurm: $((SECONDS - t0)) s"
else
"${SUBMIT[@]}" > "$W/submit1.txt"
JOBS=$(sed -n 's/^jobs file: //p' "$W/submit1.txt")
RENDER=$(awk '$1 == "render" {print $2}' "$JOBS")
# Kill render shard 1 mid-run. A tiny shard renders in about a second, so the test holds it with
# SIGSTOP as soon as it runs and lets it go on in small steps until its shard store holds some,
# not all, of its items committed and its run is still open; then scancel.
victim=${RENDER}_1
store=$W/sharded/shards/render/1-of-$N
progress() {  # "<committed render items of its own run> <status of its last run>"
  python3 - "$store/index.sqlite" <<'PY' 2>/dev/null || echo "0 none"
import json, sqlite3, sys
c = sqlite3.connect(f"file:{sys.argv[1]}?mode=ro", uri=True, timeout=5)
base = json.loads(c.execute("SELECT value FROM meta WHERE key='shard'").fetchone()[0])["base_max_run"]
n = c.execute("SELECT COUNT(*) FROM heads WHERE stage='render' AND run_id > ?", (base,)).fetchone()[0]
r = c.execute("SELECT status FROM runs WHERE id > ? ORDER BY id DESC LIMIT 1", (base,)).fetchone()
print(n, r[0] if r else "none")
PY
}
pid=
for i in $(seq 12000); do
  pid=$(pgrep -f -- "rp-render .*--shard 1/$N" | head -1 || true)
  [ -n "$pid" ] && break
  sleep 0.01
done
[ -n "$pid" ] || { say "FAILED: render shard 1 never started"; exit 1; }
kill -STOP "$pid"
killed=0
for i in $(seq 2000); do
  read -r n status < <(progress)
  if [ "$n" -ge 1 ] && [ "$status" = running ]; then
    scancel "$victim"; kill -CONT "$pid" 2>/dev/null || true; killed=1
    say "scancel $victim mid-run: $n of its render items committed, its run still open"
    break
  fi
  [ "$status" = ok ] && break
  kill -CONT "$pid"; sleep 0.02; kill -STOP "$pid" 2>/dev/null || break
done
[ $killed = 1 ] || { kill -CONT "$pid" 2>/dev/null || true; say "FAILED: could not catch render shard 1 mid-run ($n, $status)"; exit 1; }
# Wait for Slurm to settle (dependants of the killed array are cancelled).
ids=$(awk '{print $2}' "$JOBS" | paste -sd,)
while squeue -h -j "$ids" 2>/dev/null | grep -q .; do sleep 0.5; done
rstate=$(scontrol -o show job "$victim" 2>/dev/null | grep -o 'JobState=[A-Z]*' | head -1)
mstate=$(scontrol -o show job "$(awk '$1 == "merge-render" {print $2}' "$JOBS")" 2>/dev/null | grep -o 'JobState=[A-Z]*' | head -1)
say "after the kill: render shard 1 $rstate, merge-render $mstate"
[ "$mstate" = JobState=CANCELLED ] || { say "FAILED: the render merge should have been cancelled"; exit 1; }
python3 - "$store/index.sqlite" <<'PY'
import sqlite3, sys
c = sqlite3.connect(f"file:{sys.argv[1]}?mode=ro", uri=True)
print("slurm-test: killed shard's last run:", c.execute("SELECT id, stage, status FROM runs ORDER BY id DESC LIMIT 1").fetchone())
PY

say "submitting again (resume)"
t0=$SECONDS
"${SUBMIT[@]}" --wait > "$W/submit2.txt" || { cat "$W/submit2.txt"; exit 1; }
say "resumed run: $((SECONDS - t0)) s"
JOBS2=$(sed -n 's/^jobs file: //p' "$W/submit2.txt")
grep -h "^render:" "$(dirname "$JOBS2")/logs/render-1.out" | sed 's/^/slurm-test:   rerun of render shard 1: /' || true
grep -h "^merge" "$(dirname "$JOBS2")/logs/merge-render.out" | sed 's/^/slurm-test:   /' || true
fi
JOBS2=$(sed -n 's/^jobs file: //p' "$W/submit2.txt")
merge_s=$(cat "$(dirname "$(dirname "$JOBS2")")"/*/logs/merge-*.out | sed -n 's/^merge: done in \([0-9.]*\) s/\1/p' | awk '{s += $1} END {printf "%.2f", s}')
say "merges: ${merge_s:-0} s in all (rp-merge's own time, both submissions)"

"$BIN/rp-inspect" --config pipeline.toml --cache "$W/plain" dump > "$W/plain.dump"
"$BIN/rp-inspect" --config pipeline.toml --cache "$W/sharded" dump > "$W/sharded.dump"
if ! cmp -s "$W/plain.dump" "$W/sharded.dump"; then
  diff "$W/plain.dump" "$W/sharded.dump" | head -20
  say "FAILED: the sharded store differs from the unsharded one"; exit 1
fi
for f in table.csv errors.csv; do
  cmp "$W/plain-out/$f" "$W/sharded-out/$f" || { say "FAILED: $f differs"; exit 1; }
done
"$BIN/rp-inspect" --config pipeline.toml --cache "$W/sharded" check >/dev/null
heads=$(grep -c '^head' "$W/plain.dump"); arts=$(grep -c '^artifact' "$W/plain.dump")
recs=$(grep -vc '^head\|^artifact' "$W/plain.dump")
say "OK: N = $N shards through Slurm$([ "${KILL:-1}" = 0 ] || echo " (one killed and resumed)") = unsharded, byte for byte:"
say "  $heads heads, $arts artifact hashes, $recs records (rp-inspect dump), table.csv and errors.csv"
[ -n "${KEEP_WORK:-}" ] || rm -rf "$W/plain" "$W/sharded" "$W/dataset"
