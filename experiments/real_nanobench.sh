#!/usr/bin/env bash
# Table I on real flights: the NanoBench Crazyflie logs (data=nanobench), every model of the zoo, both linear floors
# and the oracle-regime rows, on the four by-flight splits (data/nanobench_splits.py), several training seeds each.
#
#   DATA=<your copy of the NanoBench release> bash experiments/real_nanobench.sh        search, train, score, tables
#   DATA=... bash experiments/real_nanobench.sh tables                                  only redraw the tables
#   SPLITS="path speed controller battery" SEEDS="0 1 2" SLOW_SEEDS="0 1 2" STEPS=600 MAX_STEPS=2400 JOBS=2
#   LR_STEPS=300 LR_FACTORS="1 3 10" EVAL_STRIDE=5 OUT=outputs/real_nanobench
#
# The protocol of experiments/benchmark.sh at the size of this data (about 130k airborne samples in all): each model
# with an optimizer is first trained at its config's lr times each of LR_FACTORS (seed 0, LR_STEPS steps, on the
# first split) and takes the one with the lowest final val/rmse_norm; then every run trains STEPS optimizer steps at
# batch 256 (closed-form models are fitted), validating every VAL_EVERY steps on the split's validation flights
# (training flights held out whole, never a test flight), and a model whose seed-mean curve on the first split has
# not flattened (< 2% better over the last third: experiments/learning_curves.py) gets its budget doubled, up to
# MAX_STEPS, on every split. The learning rate and the budget are chosen on the first split's validation flights
# only, so no test flight of any split decides anything. Oracle rows: the unconditioned diffusion model and the MLP
# given the true battery voltage as one more frame input (data.oracle_inputs=[vbat]). Scores: evaluate.py
# eval=open_loop on the split's test flights, diffusion and GP on the mean of 16 draws, CRPS beside it. Runs
# resume and finished steps are skipped, as in benchmark.sh. SLOW_SEEDS are the training seeds of gp and gpt2 (the
# slowest to train); the closed-form fits (linear, sysid) are deterministic given the data and run on the first seed
# only. Every EVAL_STRIDE-th test window is scored (windows 10 ms apart share 10 of their 11 frames).
set -euo pipefail
cd "$(dirname "$0")/.."
stage=${1:-all}
case $stage in all|tables) ;; *) echo "stage=$stage; choose all or tables" >&2; exit 2 ;; esac
: "${DATA:?set DATA to a folder holding the NanoBench logs (*.csv or *.csv.gz with their *_metadata.yaml)}"
SPLITS=${SPLITS:-path speed controller battery}
SEEDS=${SEEDS:-0 1 2}
SLOW_SEEDS=${SLOW_SEEDS-$SEEDS}
EVAL_STRIDE=${EVAL_STRIDE:-5}
STEPS=${STEPS:-600}
MAX_STEPS=${MAX_STEPS:-2400}
VAL_EVERY=${VAL_EVERY:-100}
JOBS=${JOBS:-2}
LR_STEPS=${LR_STEPS:-300}
LR_FACTORS=${LR_FACTORS:-1 3 10}
OUT=${OUT:-outputs/real_nanobench}
PY=${PY:-.venv/bin/python}
first_split=${SPLITS%% *}
export WANDB_MODE=offline WANDB_SILENT=true OMP_NUM_THREADS=1 PY OUT DATA STEPS VAL_EVERY LR_STEPS first_split \
  EVAL_STRIDE
BUDGETS=$OUT/budgets.txt
export BUDGETS

# name -> train.py overrides
MODELS=("regime_diffusion:model=regime_diffusion" "diffusion:model=diffusion" "mlp:model=mlp"
        "linear_frame:model=linear" "linear_window:model=linear model.config.inputs=window" "sysid:model=sysid"
        "gp:model=gp" "gpt2:model=gpt2"
        "oracle_diffusion:model=diffusion data.oracle_inputs=[vbat]" "oracle_mlp:model=mlp data.oracle_inputs=[vbat]")
TUNED=(regime_diffusion diffusion mlp gp gpt2)  # the models with an optimizer; an oracle row takes its model's lr

overrides() {  # overrides <name>
  for entry in "${MODELS[@]}"; do
    if [ "${entry%%:*}" = "$1" ]; then echo "${entry#*:}"; fi
  done
}

data_args() {  # data_args <split>
  echo "data=nanobench data.path=$DATA data.split=$1"
}

finished() {  # finished <folder> [<input>]
  [ -f "$1/metrics.json" ] && { [ -z "${2:-}" ] || [ "$1/metrics.json" -nt "$2" ]; }
}

step() {  # step <label> <folder> <command...>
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

lr_jobs() {
  for name in "${TUNED[@]}"; do
    case $name in gp|gpt2) [ -n "$SLOW_SEEDS" ] || continue ;; esac  # not run at all: nothing to tune
    base=$($PY train.py $(overrides "$name") --cfg job -p model.optimizer.lr | tail -1)
    for f in $LR_FACTORS; do
      lr=$($PY -c "print(f'{$base * $f:g}')")
      echo "${name}_lr$lr $(overrides "$name") model.optimizer.lr=$lr"
    done
  done
}

lr_search() {  # lr_search <run> <overrides...>
  name=$1; shift
  finished "$OUT/lr_search/$name" || step "lr search $name" "$OUT/lr_search/$name" $PY train.py "$@" \
    $(data_args "$first_split") seed=0 threads=1 trainer.max_steps="$LR_STEPS" trainer.val_check_interval="$VAL_EVERY" \
    task_name=real_nanobench run_name="lr_$name" logger=csv || true
}

lr_of() {  # lr_of <name>
  [ -f "$OUT/lr_choice.txt" ] || return 0
  want=${1#oracle_}
  while read -r model lr; do
    if [ "$model" = "$want" ]; then echo "model.optimizer.lr=$lr"; fi
  done < "$OUT/lr_choice.txt"
}

raised_budget() {  # raised_budget <name>
  [ -f "$BUDGETS" ] || return 0
  while read -r model n; do
    if [ "$model" = "$1" ]; then echo "$n"; fi
  done < "$BUDGETS"
}

trained_to() {
  $PY -c 'import json, sys; print(json.load(open(sys.argv[1]))["train/steps"])' "$1/metrics.json" 2>/dev/null || echo 0
}

jobs() {  # one line per job: <split> <name>_s<seed> <overrides...>; the first split's runs first
  for split in $SPLITS; do
    for seed in $SEEDS; do
      for entry in "${MODELS[@]}"; do
        name=${entry%%:*}
        case $name in
          gp|gpt2) [[ " $SLOW_SEEDS " == *" $seed "* ]] || continue ;;
          linear_*|sysid) [ "$seed" = "${SEEDS%% *}" ] || continue ;;
        esac
        line="$split ${name}_s$seed seed=$seed ${entry#*:} $(lr_of "$name")"
        echo "${line% }"
      done
    done
  done
}

pipeline() {  # pipeline <split> <name> <overrides...>
  split=$1 name=$2; shift 2
  mkdir -p "$OUT/locks"
  exec 9> "$OUT/locks/${split}_$name"
  flock -n 9 || { echo "$split/$name: being worked on by another process, skipped"; return 0; }
  log=(task_name=real_nanobench run_name="${split}_$name" logger=csv)
  run=$OUT/$split/train/$name
  raised=$(raised_budget "${name%_s*}")
  steps=${raised:-$STEPS}
  if ! finished "$run" || { [ -n "$raised" ] && [ "$(trained_to "$run")" -lt "$raised" ]; }; then
    step "train $split/$name to $steps steps" "$run" $PY train.py "$@" $(data_args "$split") threads=1 \
      trainer.max_steps="$steps" trainer.val_check_interval="$VAL_EVERY" "${log[@]}" || return 0
  fi
  finished "$OUT/$split/open_loop/$name" "$run/predictor.pt" || step "open_loop $split/$name" \
    "$OUT/$split/open_loop/$name" $PY evaluate.py eval=open_loop ckpt_path="$run/predictor.pt" $(data_args "$split") \
    $(for o in "$@"; do case $o in data.oracle_inputs=*) echo "$o" ;; esac; done) eval.n_samples=16 eval.window_stride="$EVAL_STRIDE" "${log[@]}" || true
}
export -f finished step pipeline lr_search raised_budget trained_to data_args

t0=$(date +%s)
if [ "$stage" = all ]; then
  lr_jobs | xargs -P "$JOBS" -L 1 bash -c 'lr_search "$@"' _
  $PY experiments/lr_choice.py "$OUT/lr_search" --table "$OUT/lr_search.md" > "$OUT/lr_choice.txt"
  cat "$OUT/lr_choice.txt"
  jobs | xargs -P "$JOBS" -L 1 bash -c 'pipeline "$@"' _
  while $PY experiments/learning_curves.py "$OUT/$first_split/train" --out "$OUT/learning_curves.png" \
      --raise-budgets "$BUDGETS" --steps "$STEPS" --max-steps "$MAX_STEPS"; do
    jobs | xargs -P "$JOBS" -L 1 bash -c 'pipeline "$@"' _
  done
fi
for split in $SPLITS; do
  $PY experiments/tables.py --open "$OUT/$split/open_loop" --out "$OUT/table_$split.md" > /dev/null
done
echo "real_nanobench ($stage): $(( $(date +%s) - t0 )) s"
