#!/usr/bin/env bash
# The benchmark behind Tables I and II: every model of the zoo trained with several seeds at one budget, each run
# scored open loop (validation flight, events flight, controller-shift flight) and closed loop (4 cells x TRIALS
# trials, the same trial seeds for every method), the controller alone with and without integral action, then the
# tables over training seeds.
#
#   bash experiments/benchmark.sh            search learning rates, train + evaluate every run (resumable), tables
#   bash experiments/benchmark.sh tables     only redraw the tables from what is there
#   SEEDS="0 1 2" SLOW_SEEDS="0 1 2" STEPS=3000 MAX_STEPS=50000 TRIALS=5 JOBS=2 OUT=outputs/benchmark \
#     bash experiments/benchmark.sh
#   LR_STEPS=1000 LR_FACTORS="1 3 10"        the learning-rate search (below)
#
# Budget rule: every trainable model starts with STEPS optimizer steps at batch 256 (closed-form models are fitted
# on every training window); validation every 250 steps records the learning curve. A model whose seed-mean curve
# has not flattened (experiments/learning_curves.py: < 2% improvement over the last third) gets its budget doubled,
# up to MAX_STEPS (the paper's 50k), all its seeds continue from their last.ckpt (constant learning rate, so that is
# the longer run) and are scored again; $OUT/budgets.txt records each model's budget. Learning rates: each model with
# an optimizer is first trained at its config's lr times each of LR_FACTORS (seed 0, LR_STEPS steps) and flies the
# benchmark at the one with the lowest final val/rmse_norm (held-out windows of the training set, no benchmark
# flight; experiments/lr_choice.py). Factors below 1 are left out: at a budget this far short of convergence a
# smaller step did not win in any earlier run. SLOW_SEEDS are the training
# seeds of gp and gpt2 (the slowest to train and to fly). Each run's pipeline (train, open loop, closed loop) is one
# job; JOBS jobs share the CPU, one torch thread each. A finished step (its metrics.json exists) is skipped, an
# interrupted training resumes from last.ckpt, and a run being worked on by another process is skipped. A training
# counts as finished at its model's budget; a score, when it is newer than the predictor it scored.
set -euo pipefail
cd "$(dirname "$0")/.."
stage=${1:-all}
case $stage in all|tables) ;; *) echo "stage=$stage; choose all or tables" >&2; exit 2 ;; esac
SEEDS=${SEEDS:-0 1 2}
SLOW_SEEDS=${SLOW_SEEDS:-$SEEDS}
STEPS=${STEPS:-3000}
MAX_STEPS=${MAX_STEPS:-50000}
TRIALS=${TRIALS:-5}
JOBS=${JOBS:-2}
LR_STEPS=${LR_STEPS:-1000}
LR_FACTORS=${LR_FACTORS:-1 3 10}
OUT=${OUT:-outputs/benchmark}
PY=${PY:-.venv/bin/python}
export WANDB_MODE=offline WANDB_SILENT=true OMP_NUM_THREADS=1 PY OUT STEPS TRIALS LR_STEPS
BUDGETS=$OUT/budgets.txt
export BUDGETS

# name -> train.py overrides
MODELS=("regime_diffusion:model=regime_diffusion" "diffusion:model=diffusion" "mlp:model=mlp"
        "linear_frame:model=linear" "linear_window:model=linear model.config.inputs=window" "sysid:model=sysid"
        "gp:model=gp" "gpt2:model=gpt2")

TUNED=(regime_diffusion diffusion mlp gp gpt2)  # the models with an optimizer

overrides() {  # overrides <name>: the model's train.py overrides from MODELS
  for entry in "${MODELS[@]}"; do
    if [ "${entry%%:*}" = "$1" ]; then echo "${entry#*:}"; fi
  done
}

lr_jobs() {  # one line per search run: <model>_lr<value> <train.py overrides...>
  for name in "${TUNED[@]}"; do
    base=$($PY train.py $(overrides "$name") --cfg job -p model.optimizer.lr | tail -1)
    for f in $LR_FACTORS; do
      lr=$($PY -c "print(f'{$base * $f:g}')")
      echo "${name}_lr$lr $(overrides "$name") model.optimizer.lr=$lr"
    done
  done
}

lr_search() {  # lr_search <run> <train.py overrides...>
  name=$1; shift
  finished "$OUT/lr_search/$name" || step "lr search $name" "$OUT/lr_search/$name" $PY train.py "$@" seed=0 \
    threads=1 trainer.max_steps="$LR_STEPS" trainer.val_check_interval=250 task_name=benchmark run_name="lr_$name" \
    logger=csv || true
}

lr_of() {  # lr_of <model>: the searched learning rate as an override (nothing for closed-form models)
  [ -f "$OUT/lr_choice.txt" ] || return 0
  while read -r model lr; do
    if [ "$model" = "$1" ]; then echo "model.optimizer.lr=$lr"; fi
  done < "$OUT/lr_choice.txt"
}

jobs() {  # one line per job: <name> <train.py overrides...>; seeds outer, so the first seeds finish first
  echo "none model=none"
  echo "asmc_integral model=none controller=asmc_integral"
  for seed in $SEEDS; do
    for entry in "${MODELS[@]}"; do
      name=${entry%%:*}
      case $name in gp|gpt2) [[ " $SLOW_SEEDS " == *" $seed "* ]] || continue ;; esac
      line="${name}_s$seed seed=$seed ${entry#*:} $(lr_of "$name")"
      echo "${line% }"  # xargs -L joins a line that ends in a blank with the next one
    done
  done
}

raised_budget() {  # raised_budget <model>: its training steps when budgets.txt raised them (else nothing)
  [ -f "$BUDGETS" ] || return 0
  while read -r model n; do
    if [ "$model" = "$1" ]; then echo "$n"; fi
  done < "$BUDGETS"
}

trained_to() {  # trained_to <run folder>: the steps its metrics.json records (0 when there is none)
  $PY -c 'import json, sys; print(json.load(open(sys.argv[1]))["train/steps"])' "$1/metrics.json" 2>/dev/null || echo 0
}

finished() {  # finished <folder> [<input>]: <folder>/metrics.json exists (and is newer than <input>)
  [ -f "$1/metrics.json" ] && { [ -z "${2:-}" ] || [ "$1/metrics.json" -nt "$2" ]; }
}

step() {  # step <label> <folder> <command...>: run the command into <folder>, its output in <folder>.log
  label=$1 dir=$2; shift 2
  mkdir -p "$(dirname "$dir")"
  start=$(date +%s)
  if "$@" hydra.run.dir="$dir" > "$dir.log" 2>&1; then
    echo "$label: $(( $(date +%s) - start )) s"
  else
    echo "$label: FAILED, see $dir.log"
    return 1
  fi
}

pipeline() {  # pipeline <name> <train.py overrides...>
  name=$1; shift
  mkdir -p "$OUT/locks"
  exec 9> "$OUT/locks/$name"
  flock -n 9 || { echo "$name: being worked on by another process, skipped"; return 0; }
  log=(task_name=benchmark run_name="$name" logger=default logger.wandb.group=benchmark)
  closed=(eval=closed_loop eval.trials="$TRIALS" eval.workers=1 eval.plots=false "${log[@]}")
  if [ "$1" = model=none ]; then  # the controller alone: closed loop only
    finished "$OUT/closed_loop/$name" || step "closed_loop $name" "$OUT/closed_loop/$name" $PY evaluate.py "$@" \
      "${closed[@]}" || true
    return 0
  fi
  run=$OUT/train/$name
  raised=$(raised_budget "${name%_s*}")
  steps=${raised:-$STEPS}
  # Train when not trained yet, interrupted, or its budget was raised (closed-form fits have no budget to raise).
  if ! finished "$run" || { [ -n "$raised" ] && [ "$(trained_to "$run")" -lt "$raised" ]; }; then
    step "train $name to $steps steps" "$run" $PY train.py "$@" threads=1 trainer.max_steps="$steps" \
      trainer.val_check_interval=250 "${log[@]}" || return 0
  fi
  predictor=$run/predictor.pt
  finished "$OUT/open_loop/$name" "$predictor" || step "open_loop $name" "$OUT/open_loop/$name" $PY evaluate.py \
    eval=open_loop ckpt_path="$predictor" eval.n_samples=16 "${log[@]}" || true
  finished "$OUT/closed_loop/$name" "$predictor" || step "closed_loop $name" "$OUT/closed_loop/$name" \
    $PY evaluate.py ckpt_path="$predictor" "${closed[@]}" || true
}
export -f finished step pipeline lr_search raised_budget trained_to

t0=$(date +%s)
if [ "$stage" = all ]; then
  $PY -m aermani.data.generate
  lr_jobs | xargs -P "$JOBS" -L 1 bash -c 'lr_search "$@"' _
  $PY experiments/lr_choice.py "$OUT/lr_search" --table experiments/results/lr_search.md > "$OUT/lr_choice.txt"
  cat "$OUT/lr_choice.txt"
  jobs | xargs -P "$JOBS" -L 1 bash -c 'pipeline "$@"' _
  # Raise the budget of every model whose curve has not flattened, continue its runs, score them again; until all
  # have flattened or reached MAX_STEPS.
  while $PY experiments/learning_curves.py "$OUT/train" --raise-budgets "$BUDGETS" --steps "$STEPS" \
      --max-steps "$MAX_STEPS"; do
    jobs | xargs -P "$JOBS" -L 1 bash -c 'pipeline "$@"' _
  done
fi
$PY experiments/tables.py --open "$OUT/open_loop" --closed "$OUT/closed_loop" \
  --out experiments/results/benchmark_tables.md
# the README's headline table, with each model's training steps
$PY experiments/tables.py --open "$OUT/open_loop" --closed "$OUT/closed_loop" --train "$OUT/train" --summary \
  > experiments/results/benchmark_summary.md
echo "benchmark ($stage): $(( $(date +%s) - t0 )) s"
