#!/usr/bin/env bash
# Open-loop (Table I) and closed-loop (Table II) evaluation of trained zoo runs, then the collected tables.
#   bash experiments/eval_zoo.sh open   <run_dir>... [none] (each run_dir holds predictor.pt; row name = folder name;
#                                                           none: H_hat = 0 in Table I, the controller alone in II)
#   bash experiments/eval_zoo.sh closed <run_dir>... [none] [asmc_integral] (asmc_integral: the controller alone
#                                                           with integral action, conf/controller/asmc_integral.yaml)
# The linear floors are ordinary runs: python train.py model=linear hydra.run.dir=outputs/zoo/train/linear_frame
# and model.config.inputs=window into .../linear_window. Table I scores each run on the validation flight and the
# benchmark flights (built once by python -m aermani.data.generate, or on first use).
# Extra Hydra overrides via EVAL_ARGS, e.g. EVAL_ARGS="eval.trials=2".
set -euo pipefail
cd "$(dirname "$0")/.."
kind=$1; shift
OUT=${OUT:-outputs/zoo/${kind}_loop}
for run in "$@"; do
  case $run in
    none) name=none; ckpt="model=none" ;;
    asmc_integral) name=asmc_integral; ckpt="model=none controller=asmc_integral" ;;
    *) name=$(basename "$run"); ckpt="ckpt_path=$run/predictor.pt" ;;
  esac
  [ -f "$OUT/$name/metrics.json" ] && { echo "skip $name (done)"; continue; }
  WANDB_MODE=offline .venv/bin/python evaluate.py eval=${kind}_loop $ckpt hydra.run.dir="$OUT/$name" ${EVAL_ARGS:-}
done
