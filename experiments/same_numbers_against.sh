#!/usr/bin/env bash
# Does this checkout train the seven models to the same numbers as an earlier commit? Each side (the earlier one
# from a temporary git worktree, importing its own src) trains every model for STEPS steps at seed 0 on the tests'
# tiny simulated dataset (tests/conftest.py TINY_DATA, generated once per side) and prints its val/rmse_norm with
# every digit; the last column says whether the two are the same float.
#
#   bash experiments/same_numbers_against.sh [COMMIT] [STEPS]      (defaults: bf53e69, the code before vehicles; 30)
set -euo pipefail
cd "$(dirname "$0")/.."
COMMIT=${1:-bf53e69} STEPS=${2:-30}
PY=${PY:-$PWD/.venv/bin/python}
MODELS=(regime_diffusion diffusion mlp gp gpt2 sysid linear)
git rev-parse --verify --quiet "$COMMIT^{commit}" > /dev/null \
  || { echo "error: COMMIT=$COMMIT is not a commit of this repository" >&2; exit 2; }
[[ "$STEPS" =~ ^[1-9][0-9]*$ ]] || { echo "error: STEPS=$STEPS must be a whole number >= 1" >&2; exit 2; }
WORK=$(mktemp -d)
OLD=$WORK/aermani-$COMMIT
git worktree add --detach --quiet "$OLD" "$COMMIT"
trap 'git worktree remove --force "$OLD"; rm -rf "$WORK"' EXIT
TINY=(data.flight_s=12 data.validation.duration_s=8 data.segment_s=4 data.batch_size=32
      data.validation.benchmark.events.duration_s=12 data.validation.benchmark.shift.duration_s=8)
export WANDB_MODE=offline WANDB_SILENT=true OMP_NUM_THREADS=1

score() {  # score TREE OUT MODEL: train one model in TREE, print its val/rmse_norm
  mkdir -p "$2"
  (cd "$1" && AERMANI_ROOT="$2" PYTHONPATH="$1/src" "$PY" train.py "model=$3" "${TINY[@]}" "data.root=$2/datasets" \
     "trainer.max_steps=$STEPS" logger=none callbacks=none "hydra.run.dir=$2/$3" > "$2/$3.log" 2>&1) \
    || { echo "error: $3 failed in $1 (log: $2/$3.log)" >&2; exit 1; }
  "$PY" -c "import json, sys; print(repr(json.load(open(sys.argv[1]))['val/rmse_norm']))" "$2/$3/metrics.json"
}

echo "val/rmse_norm after $STEPS steps, seed 0, tiny data; $COMMIT against $(git rev-parse --short HEAD)$(
  git diff --quiet HEAD -- src conf || echo ' (uncommitted changes)'), $(date -u +%F' '%H:%M) UTC"
printf "%-18s %-22s %-22s %s\n" model "$COMMIT" "this checkout" same
for m in "${MODELS[@]}"; do
  a=$(score "$OLD" "$WORK/old" "$m")
  b=$(score "$PWD" "$WORK/new" "$m")
  printf "%-18s %-22s %-22s %s\n" "$m" "$a" "$b" "$([[ "$a" == "$b" ]] && echo yes || echo NO)"
done
echo "wall ${SECONDS} s"
