#!/usr/bin/env bash
# Issue 24, route 3 (on-policy rounds, DAgger-style; data.collection=onpolicy, src/aermani/data/onpolicy.py): per
# chain (one model and training seed), round 0 trains on the paper's PID set; round r+1's set is round r's plus the
# training paths flown by the ASMC with round r's model as H_hat (python -m aermani.eval.onpolicy_flights), and the
# same model and seed are retrained on it. Every round is scored like experiments/vehicle_not_controller.sh scores
# route 1: Table I (open loop), Table II on a reduced cell set with the guards on and off, and the slopes
# (experiments/feedback_path.py --no-fly); the rounds in FULL_ROUNDS also fly the benchmark's whole Table II (4 cells
# x 5 trials, trial seeds 0-4) with the guards on and off, into table2_on/ and table2_off/.
# Results: experiments/results/vehicle_not_controller_route3.md. Usage:
#   OUT=/tmp/onpolicy ROUNDS="0 1 2" CHAINS="linear_window:0 mlp:0" ONPOLICY=data.onpolicy.flight_s=100 \
#     FULL_ROUNDS="1 2" bash experiments/onpolicy_rounds.sh
# OUT must hold outputs/datasets/ with the benchmark's data (keys edd422d0b4e89f52, 9408a4d6f34304bc) or generates
# it. Every step runs under nice (NICE, default 10) with one torch thread, one at a time; a step whose output exists
# is skipped.
set -euo pipefail
OUT=${OUT:?set OUT to a run folder}
mkdir -p "$OUT"/{train,open_loop,closed_loop_on,closed_loop_off,table2_on,table2_off,slopes,data}
ROUNDS=${ROUNDS:-0 1 2}
CHAINS=${CHAINS:-linear_window:0 mlp:0}
TRIALS=${TRIALS:-2}
CELLS=${CELLS:-[300]}
SPEEDS=${SPEEDS:-[0.5]}
NICE=${NICE:-10}
CL_ROUNDS=${CL_ROUNDS:-$ROUNDS}  # the rounds whose reduced Table II is flown
FULL_ROUNDS=${FULL_ROUNDS:-}  # the rounds whose whole Table II is flown
ONPOLICY=${ONPOLICY:-}  # further data.onpolicy overrides of every round, e.g. data.onpolicy.flight_s=100
PY=${PY:-.venv/bin/python}
export AERMANI_ROOT=$OUT OMP_NUM_THREADS=1 WANDB_MODE=offline WANDB_SILENT=true
run() { echo "+ $(date -u +%T) $*" >&2; nice -n "$NICE" "$PY" "$@"; }

declare -A MODEL=(
  [mlp]="model=mlp model.optimizer.lr=1e-2 trainer.max_steps=3000"
  [linear_window]="model=linear model.config.inputs=window"
  [regime_diffusion]="model=regime_diffusion model.optimizer.lr=2e-3 trainer.max_steps=3000"
)
declare -A GUARD=([on]="" [off]="eval.h_filter_hz=null predictor.clip_frames_std=null")

for chain in $CHAINS; do
  name=${chain%%:*}
  seed=${chain##*:}
  predictors=""
  for r in $ROUNDS; do
    run_name=${name}_s${seed}_r${r}
    data=()
    if [ "$r" != 0 ]; then
      data=(data.collection=onpolicy "data.onpolicy.predictors=[${predictors}]" $ONPOLICY)
      d=$OUT/data/$run_name.txt
      if [ ! -f "$d" ]; then
        run -m aermani.eval.onpolicy_flights "${data[@]}" > "$d.tmp" 2> "${d%.txt}.log"
        mv "$d.tmp" "$d"
      fi
    fi
    tr=$OUT/train/$run_name
    [ -f "$tr/metrics.json" ] || run train.py seed="$seed" ${MODEL[$name]} "${data[@]}" threads=1 \
      trainer.val_check_interval=250 logger=csv hydra.run.dir="$tr" > "$tr.log" 2>&1
    ol=$OUT/open_loop/$run_name
    [ -f "$ol/metrics.json" ] || run evaluate.py eval=open_loop ckpt_path="$tr/predictor" eval.n_samples=16 \
      eval.plots=false hydra.run.dir="$ol" > "$ol.log" 2>&1
    for g in on off; do
      case " $CL_ROUNDS " in *" $r "*) ;; *) continue ;; esac
      cl=$OUT/closed_loop_$g/$run_name
      [ -f "$cl/metrics.json" ] || run evaluate.py eval=closed_loop ckpt_path="$tr/predictor" eval.trials="$TRIALS" \
        eval.payloads_g="$CELLS" eval.speeds="$SPEEDS" eval.workers=1 eval.plots=false ${GUARD[$g]} \
        hydra.run.dir="$cl" > "$cl.log" 2>&1
    done
    for g in on off; do
      case " $FULL_ROUNDS " in *" $r "*) ;; *) continue ;; esac
      cl=$OUT/table2_$g/$run_name
      [ -f "$cl/metrics.json" ] || run evaluate.py eval=closed_loop ckpt_path="$tr/predictor" eval.trials=5 \
        eval.workers=1 eval.plots=false ${GUARD[$g]} hydra.run.dir="$cl" > "$cl.log" 2>&1
    done
    sl=$OUT/slopes/$run_name.txt
    if [ ! -f "$sl" ]; then
      run -m experiments.feedback_path --no-fly "$tr/predictor" > "$sl.tmp" 2> "${sl%.txt}.log"
      mv "$sl.tmp" "$sl"
    fi
    predictors=${predictors:+$predictors,}$tr/predictor
  done
done
