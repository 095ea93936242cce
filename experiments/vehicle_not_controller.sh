#!/usr/bin/env bash
# Issue 24, route 1 (control-affine residual): the DNN and the two linear ridges, plain against affine, trained and
# scored under the benchmark's protocol (experiments/plans/benchmark.py: the MLP's searched lr 1e-2 and its 3000-step
# budget, the benchmark's training set and flights), Table II on a reduced cell set with the guards on and off.
# Results: experiments/results/vehicle_not_controller.md. Usage (from the repository root):
#   OUT=/tmp/affine SEEDS="0 1 2" TRIALS=2 CELLS="[300]" SPEEDS="[0.5]" bash experiments/vehicle_not_controller.sh
# OUT must hold outputs/datasets/ with the benchmark's data (keys edd422d0b4e89f52, 9408a4d6f34304bc) or generates
# it. Every step runs under nice -n 10 with one torch thread, one at a time; a step whose metrics.json exists is
# skipped.
set -euo pipefail
OUT=${OUT:?set OUT to a run folder}
mkdir -p "$OUT"/{train,open_loop,closed_loop_on,closed_loop_off}
SEEDS=${SEEDS:-0 1 2}
TRIALS=${TRIALS:-2}
CELLS=${CELLS:-[300]}
SPEEDS=${SPEEDS:-[0.5]}
PY=${PY:-.venv/bin/python}
export AERMANI_ROOT=$OUT OMP_NUM_THREADS=1 WANDB_MODE=offline WANDB_SILENT=true
run() { echo "+ $*" >&2; nice -n 10 "$PY" "$@"; }

declare -A MODEL=(
  [mlp]="model=mlp model.optimizer.lr=1e-2 trainer.max_steps=3000"
  [mlp_affine]="model=mlp model.optimizer.lr=1e-2 trainer.max_steps=3000 model.config.residual=affine"
  [linear_frame]="model=linear"
  [linear_frame_affine]="model=linear model.config.residual=affine"
  [linear_window]="model=linear model.config.inputs=window"
  [linear_window_affine]="model=linear model.config.inputs=window model.config.residual=affine"
)
ORDER=${ORDER:-mlp_affine mlp linear_frame_affine linear_frame linear_window_affine linear_window}
declare -A GUARD=([on]="" [off]="eval.h_filter_hz=null predictor.clip_frames_std=null")
# An affine model is also flown with every solve refused (controller.affine_cond_max=1: the 2-norm condition number
# is >= 1), so its H_hat is a + B tau_(t-1), the fallback, at every control step: folders closed_loop_prev_<guards>.

for name in $ORDER; do
  for seed in $SEEDS; do
    case $name in linear*) [ "$seed" = "$(echo $SEEDS | cut -d' ' -f1)" ] || continue ;; esac  # closed form: one fit
    run_name=${name}_s${seed}
    tr=$OUT/train/$run_name
    [ -f "$tr/metrics.json" ] || run train.py seed="$seed" ${MODEL[$name]} threads=1 trainer.val_check_interval=250 \
      logger=csv hydra.run.dir="$tr" > "$tr.log" 2>&1
    ol=$OUT/open_loop/$run_name
    [ -f "$ol/metrics.json" ] || run evaluate.py eval=open_loop ckpt_path="$tr/predictor" eval.n_samples=16 \
      eval.plots=false hydra.run.dir="$ol" > "$ol.log" 2>&1
    for g in on off; do
      cl=$OUT/closed_loop_$g/$run_name
      [ -f "$cl/metrics.json" ] || run evaluate.py eval=closed_loop ckpt_path="$tr/predictor" eval.trials="$TRIALS" \
        eval.payloads_g="$CELLS" eval.speeds="$SPEEDS" eval.workers=1 eval.plots=false ${GUARD[$g]} \
        hydra.run.dir="$cl" > "$cl.log" 2>&1
      case $name in *_affine) ;; *) continue ;; esac
      cl=$OUT/closed_loop_prev_$g/$run_name
      mkdir -p "$OUT/closed_loop_prev_$g"
      [ -f "$cl/metrics.json" ] || run evaluate.py eval=closed_loop ckpt_path="$tr/predictor" eval.trials="$TRIALS" \
        eval.payloads_g="$CELLS" eval.speeds="$SPEEDS" eval.workers=1 eval.plots=false ${GUARD[$g]} \
        controller.affine_cond_max=1 hydra.run.dir="$cl" > "$cl.log" 2>&1
    done
  done
done
