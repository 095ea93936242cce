#!/usr/bin/env bash
# Training throughput of this checkout against an earlier commit's code, interleaved in one window: each side runs
# its own experiments/bench_train.py (the earlier one from a temporary git worktree, importing its own src), at
# steady state (40 warm-up steps), PAIRS times in turn. The default COMMIT, 69015a5, is the baseline of the tables
# in experiments/results/bench_train.txt.
#
#   bash experiments/bench_train_against.sh [COMMIT] [PAIRS] [THREADS]      (defaults: 69015a5 2 2)
#
# The earlier commit's bench has one thread count and no train paths; this checkout's compares reference and fused.
set -euo pipefail
cd "$(dirname "$0")/.."
COMMIT=${1:-69015a5} PAIRS=${2:-2} THREADS=${3:-2}
PY=${PY:-$PWD/.venv/bin/python}
ARGS=(--steps 100 --warmup 40 --repeats 5 --threads "$THREADS")
git rev-parse --verify --quiet "$COMMIT^{commit}" > /dev/null \
  || { echo "error: COMMIT=$COMMIT is not a commit of this repository" >&2; exit 2; }
[[ "$PAIRS" =~ ^[1-9][0-9]*$ && "$THREADS" =~ ^[1-9][0-9]*$ ]] \
  || { echo "error: PAIRS=$PAIRS and THREADS=$THREADS must be whole numbers >= 1" >&2; exit 2; }
OLD=$(mktemp -d)/aermani-$COMMIT
git worktree add --detach --quiet "$OLD" "$COMMIT"
trap 'rm -f "$OLD/outputs"; git worktree remove --force "$OLD"' EXIT
rm -rf "$OLD/outputs" && ln -s "$PWD/outputs" "$OLD/outputs"  # the same cached flights for both
export WANDB_MODE=offline
for pair in $(seq "$PAIRS"); do
  echo "== $COMMIT, pair $pair, $(date -u +%H:%M:%S) UTC, load $(cut -d' ' -f1 /proc/loadavg)"
  (cd "$OLD" && PYTHONPATH="$OLD/src" "$PY" experiments/bench_train.py "${ARGS[@]}" 2>&1 | grep -v -i warn)
  echo "== $(git rev-parse --short HEAD) (this checkout), pair $pair, $(date -u +%H:%M:%S) UTC"
  "$PY" experiments/bench_train.py "${ARGS[@]}" --paths reference fused 2>&1 | grep -v -i warn
done
