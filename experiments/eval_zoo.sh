#!/usr/bin/env bash
# Open-loop (Table I) and closed-loop (Table II) evaluation of trained zoo runs, then the collected tables.
#   bash experiments/eval_zoo.sh open   <run_dir>...      (each run_dir holds predictor.pt; row name = folder name)
#   bash experiments/eval_zoo.sh closed <run_dir>... [none] (none: the controller alone)
# Extra Hydra overrides via EVAL_ARGS, e.g. EVAL_ARGS="eval.trials=2".
set -euo pipefail
cd "$(dirname "$0")/.."
kind=$1; shift
OUT=${OUT:-outputs/zoo/${kind}_loop}
for run in "$@"; do
  if [ "$run" = none ]; then name=none; ckpt="model=none"; else name=$(basename "$run"); ckpt="ckpt_path=$run/predictor.pt"; fi
  [ -f "$OUT/$name/metrics.json" ] && { echo "skip $name (done)"; continue; }
  WANDB_MODE=offline .venv/bin/python evaluate.py eval=${kind}_loop "$ckpt" hydra.run.dir="$OUT/$name" ${EVAL_ARGS:-}
done
