#!/bin/bash
# rightplace on Slurm: writes one batch script per pipeline step and submits them with afterok
# dependencies. Every stage whose items are independent runs as a job array of N shards
# (`rp-STAGE --shard $SLURM_ARRAY_TASK_ID/N`, each into a shard store of its own), followed by a
# merge job (`rp-merge`) that brings the shards into the main store; import, train and eval run
# as single jobs. Slurm does all the scheduling; rerunning this script after a failure resubmits
# everything, and the store skips what is done (a finished shard computes nothing again).
#
#   tools/slurm/submit.sh --config pipeline.toml --cache /shared/cache --dataset /shared/dataset \
#       --out /shared/out --shards 8 [--bin target/release] [--cpus-per-task 4] \
#       [--sbatch "--partition=cpu --time=2:00:00"] [--keep-shards] [--wait]
#
# Paths are made absolute: the jobs may run on other nodes that see the same shared folders.
# With --wait the script waits for the last job and exits non-zero unless every job completed.
set -euo pipefail

usage() { sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
CONFIG=pipeline.toml; CACHE=; DATASET=; OUT=; N=; BIN=target/release; CPUS=1; EXTRA=; KEEP=0; WAIT=0
while [ $# -gt 0 ]; do
  case "$1" in
    --config) CONFIG=$2; shift 2 ;;
    --cache) CACHE=$2; shift 2 ;;
    --dataset) DATASET=$2; shift 2 ;;
    --out) OUT=$2; shift 2 ;;
    --shards) N=$2; shift 2 ;;
    --bin) BIN=$2; shift 2 ;;
    --cpus-per-task) CPUS=$2; shift 2 ;;
    --sbatch) EXTRA=$2; shift 2 ;;
    --keep-shards) KEEP=1; shift ;;
    --wait) WAIT=1; shift ;;
    -h|--help) usage ;;
    *) echo "submit.sh: unknown argument '$1'" >&2; usage ;;
  esac
done
for v in CACHE DATASET OUT N; do
  [ -n "${!v}" ] || { echo "submit.sh: --$(echo $v | tr A-Z a-z) is required" >&2; exit 2; }
done
[[ "$N" =~ ^[1-9][0-9]*$ ]] || { echo "submit.sh: --shards must be a positive integer, not '$N'" >&2; exit 2; }
command -v sbatch >/dev/null || { echo "submit.sh: sbatch not found (is this a Slurm submit host?)" >&2; exit 1; }
[ -f "$CONFIG" ] || { echo "submit.sh: $CONFIG: no such config" >&2; exit 1; }
[ -d "$DATASET" ] || { echo "submit.sh: $DATASET: no such dataset folder" >&2; exit 1; }
abs() { mkdir -p "$1" 2>/dev/null || true; (cd "$1" && pwd); }
CONFIG=$(cd "$(dirname "$CONFIG")" && pwd)/$(basename "$CONFIG")
CACHE=$(abs "$CACHE"); DATASET=$(abs "$DATASET"); OUT=$(abs "$OUT"); BIN=$(abs "$BIN")
for b in rp-import rp-predict rp-normals rp-semantics rp-scangraph rp-render rp-score rp-train rp-eval rp-merge; do
  [ -x "$BIN/$b" ] || { echo "submit.sh: $BIN/$b not found (cargo build --release --bins)" >&2; exit 1; }
done

JOBS=$CACHE/slurm/$(date +%Y%m%d-%H%M%S)-$$
mkdir -p "$JOBS/logs"
COMMON="--config $CONFIG --cache $CACHE"
KEEPFLAG=$([ $KEEP = 1 ] && echo "" || echo "--remove")

# write NAME ARRAY COMMAND: one batch script; ARRAY is "" or "0-(N-1)".
write() {
  local name=$1 array=$2 cmd=$3 f=$JOBS/$1.sbatch
  {
    echo "#!/bin/bash"
    echo "#SBATCH --job-name=rp-$name"
    echo "#SBATCH --cpus-per-task=$CPUS"
    if [ -n "$array" ]; then
      echo "#SBATCH --array=$array"
      echo "#SBATCH --output=$JOBS/logs/$name-%a.out"
    else
      echo "#SBATCH --output=$JOBS/logs/$name.out"
    fi
    echo "set -euo pipefail"
    echo "cd $(pwd)"
    echo "export RAYON_NUM_THREADS=\${SLURM_CPUS_PER_TASK:-$CPUS}"
    echo "$cmd"
  } > "$f"
  echo "$f"
}

PREV=
declare -a ORDER=()
declare -A ID=()
# submit NAME SCRIPT: submits after the previous step succeeded.
submit() {
  local dep=()
  [ -n "$PREV" ] && dep=(--dependency=afterok:$PREV --kill-on-invalid-dep=yes)
  # shellcheck disable=SC2086
  local id; id=$(sbatch --parsable "${dep[@]}" $EXTRA "$2")
  id=${id%%;*}
  ID[$1]=$id; ORDER+=("$1"); PREV=$id
}

THREADS='--threads ${SLURM_CPUS_PER_TASK:-1}'
LAST_SHARD=$((N - 1))
submit import "$(write import "" "$BIN/rp-import $COMMON $THREADS --dataset $DATASET")"
# (binary, --only flag, label of its shard stores) of each sharded step, in pipeline order.
for step in "predict rp-predict -" "normals rp-normals -" "semantics rp-semantics -" "scangraph rp-scangraph -" \
            "render rp-render -" "score rp-score -" "trainset rp-train trainset" "train rp-train train" \
            "trainscore rp-train trainscore"; do
  set -- $step
  name=$1; bin=$2; only=$([ "$3" = - ] && echo "" || echo "--only $3")
  if [ "$name" = train ]; then
    submit train "$(write train "" "$BIN/$bin $COMMON $THREADS $only")"
    continue
  fi
  submit "$name" "$(write "$name" "0-$LAST_SHARD" "$BIN/$bin $COMMON $THREADS $only --shard \${SLURM_ARRAY_TASK_ID}/$N")"
  submit "merge-$name" "$(write "merge-$name" "" "$BIN/rp-merge $COMMON --stages $name $KEEPFLAG")"
done
submit eval "$(write eval "" "$BIN/rp-eval $COMMON --out $OUT")"

printf '%s\n' "${ORDER[@]}" | while read -r n; do echo "$n ${ID[$n]}"; done > "$JOBS/jobs.txt"
echo "submitted ${#ORDER[@]} jobs ($N shards per sharded stage); scripts and logs in $JOBS"
column -t "$JOBS/jobs.txt" 2>/dev/null || cat "$JOBS/jobs.txt"
echo "follow: squeue -j $(IFS=,; echo "${ID[*]}" | tr ' ' ',')   logs: tail -f $JOBS/logs/*.out"
echo "after a failure: fix it and run this script again (done shards and merges are skipped)"
echo "jobs file: $JOBS/jobs.txt"

[ $WAIT = 1 ] || exit 0
# Wait for every job to leave the queue, then report each job's final state.
state() { scontrol -o show job "$1" 2>/dev/null | grep -o 'JobState=[A-Z_]*' | cut -d= -f2 | sort | uniq -c | tr -s ' ' | tr '\n' ' '; }
while squeue -h -j "$(IFS=,; echo "${ID[*]}" | tr ' ' ',')" 2>/dev/null | grep -q .; do sleep 1; done
bad=0
for n in "${ORDER[@]}"; do
  s=$(state "${ID[$n]}")
  echo "$n ${ID[$n]} $s"
  [[ "$s" =~ ^\ *[0-9]+\ COMPLETED\ *$ ]] || bad=1
done
[ $bad = 0 ] || { echo "submit.sh: not every job completed; logs in $JOBS/logs" >&2; exit 1; }
echo "all jobs completed; table: $OUT/table.csv"
