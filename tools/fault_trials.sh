#!/usr/bin/env bash
# SIGKILL fault trials on the tiny preset (issue 14).
#
# For each trial: copy a cache holding every stage before the target stage, start the target
# stage (import, render, score or train), SIGKILL it after a random delay, run `rp-inspect check`
# (must report a consistent cache), rerun the target stage and every later stage to the end, and
# compare the result with an uninterrupted run: every head's artifacts (content hashes), the score
# rows and Table 1 must be identical.
#
#   tools/fault_trials.sh [trials] [work folder]      (release binaries: cargo build --release --bins)
#
# Prints one line per trial and a summary; exits 1 if any trial failed.
set -u
TRIALS=${1:-52}
WORK=${2:-/tmp/rp-fault-trials}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${BIN:-$ROOT/target/release}
CFG=$ROOT/pipeline.toml
THREADS=${THREADS:-2}
STAGES=(import normals semantics scangraph render score train eval)
TARGETS=(import render score train)

rm -rf "$WORK"
mkdir -p "$WORK"
cd "$ROOT" || exit 1

bin_of() { case $1 in train) echo rp-train ;; *) echo "rp-$1" ;; esac; }

run_stage() { # cache stage
    local extra=()
    case $2 in
        import) extra=(--dataset "$WORK/ds") ;;
        eval) extra=(--out "$1.out") ;;
    esac
    "$BIN/$(bin_of "$2")" --config "$CFG" --cache "$1" --threads "$THREADS" "${extra[@]}" >"$1.log" 2>&1
}

run_from() { # cache first-stage-index
    local i
    for ((i = $2; i < ${#STAGES[@]}; i++)); do
        run_stage "$1" "${STAGES[$i]}" || { echo "stage ${STAGES[$i]} failed: $(tail -1 "$1.log")"; return 1; }
    done
}

# What a finished cache holds: each head's artifacts by content hash, the score rows, Table 1.
digest() { # cache
    {
        "$BIN/rp-inspect" --config "$CFG" --cache "$1" sql \
            "SELECT h.stage, h.item, i.status, a.name, a.blob FROM heads h JOIN items i USING(fingerprint) LEFT JOIN artifacts a USING(fingerprint) ORDER BY 1, 2, 4"
        "$BIN/rp-inspect" --config "$CFG" --cache "$1" sql \
            "SELECT query, rank, method, mode, value, valid_fraction FROM current_scores ORDER BY 1, 2, 3, 4"
        cat "$1.out/table.csv"
    } | sha256sum | cut -d' ' -f1
}

index_of() { local i; for i in "${!STAGES[@]}"; do [[ ${STAGES[$i]} == "$1" ]] && echo "$i"; done; }

echo "generating the tiny dataset"
"$BIN/rp-synth" --config "$CFG" --preset tiny --out "$WORK/ds" >/dev/null 2>&1 || { echo "rp-synth failed"; exit 1; }

echo "reference run (uninterrupted), timing each stage"
declare -A DUR
REF=$WORK/ref
for s in "${STAGES[@]}"; do
    t0=$(date +%s.%N)
    run_stage "$REF" "$s" || { echo "reference stage $s failed: $(tail -1 "$REF.log")"; exit 1; }
    DUR[$s]=$(echo "$(date +%s.%N) - $t0" | bc)
    echo "  $s: ${DUR[$s]} s"
done
WANT=$(digest "$REF")

# Caches holding every stage before each target.
for t in "${TARGETS[@]}"; do
    p=$WORK/before-$t
    k=$(index_of "$t")
    mkdir -p "$p"
    for ((i = 0; i < k; i++)); do run_stage "$p" "${STAGES[$i]}" || { echo "prefix $t failed"; exit 1; }; done
done

kills=0 finished=0 failed=0
declare -A PER
for ((n = 0; n < TRIALS; n++)); do
    t=${TARGETS[$((n % ${#TARGETS[@]}))]}
    c=$WORK/trial$n
    rm -rf "$c" "$c.out"
    if [[ -d $WORK/before-$t ]]; then cp -a "$WORK/before-$t" "$c"; fi
    # Delay uniform in log time between 20 ms and the stage's reference duration.
    delay=$(awk -v seed="$n" -v d="${DUR[$t]}" 'BEGIN { srand(seed + 1); lo = log(0.02); hi = log(d > 0.05 ? d : 0.05); printf "%.3f", exp(lo + rand() * (hi - lo)) }')
    extra=()
    [[ $t == import ]] && extra=(--dataset "$WORK/ds")
    "$BIN/$(bin_of "$t")" --config "$CFG" --cache "$c" --threads "$THREADS" "${extra[@]}" >"$c.kill.log" 2>&1 &
    pid=$!
    sleep "$delay"
    how=finished
    if kill -9 "$pid" 2>/dev/null; then how=killed; fi
    wait "$pid" 2>/dev/null
    status=ok
    if [[ -f $c/index.sqlite ]]; then
        if ! "$BIN/rp-inspect" --config "$CFG" --cache "$c" check >"$c.check" 2>&1; then
            status="check failed: $(head -3 "$c.check" | tr '\n' ' ')"
        fi
    fi
    if [[ $status == ok ]]; then
        k=$(index_of "$t")
        if out=$(run_from "$c" "$k"); then
            got=$(digest "$c")
            [[ $got == "$WANT" ]] || status="result differs from the uninterrupted run"
        else
            status="rerun failed: $out"
        fi
    fi
    [[ $how == killed ]] && kills=$((kills + 1)) || finished=$((finished + 1))
    [[ $status == ok ]] || failed=$((failed + 1))
    PER[$t]=$((${PER[$t]:-0} + 1))
    echo "trial $n: $t $how after ${delay}s: $status"
    [[ $status == ok ]] && rm -rf "$c" "$c.out" "$c.log" "$c.kill.log" "$c.check"
done
echo "summary: $TRIALS trials ($kills SIGKILLs, $finished finished before the signal): $failed failed; per stage: $(for t in "${TARGETS[@]}"; do printf '%s %s, ' "$t" "${PER[$t]:-0}"; done)"
[[ $failed == 0 ]]
