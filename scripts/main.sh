#!/usr/bin/env bash
# The main job on the built-in default: set up, generate the simulated flights, train the default model
# (regime_diffusion, reduced CPU budget), evaluate it open loop (Table I) and closed loop (Table II).
# Rerunning resumes: finished stages are reused, an interrupted training continues from last.ckpt.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export WANDB_MODE=offline WANDB_SILENT=true
PY=.venv/bin/python
RUN=outputs/main
start=$(date +%s)
$PY -m aermani.data.generate
$PY train.py hydra.run.dir=$RUN/train "$@"
# 8 samples per window for CRPS/coverage keeps the diffusion scoring within the main job's time budget.
$PY evaluate.py eval=open_loop eval.n_samples=8 ckpt_path=$RUN/train/predictor hydra.run.dir=$RUN/open_loop
$PY evaluate.py eval=closed_loop ckpt_path=$RUN/train/predictor hydra.run.dir=$RUN/closed_loop
echo
echo "== Table I (open loop, validation flight) — $RUN/open_loop/table.md"
cat $RUN/open_loop/table.md
echo
echo "== Table II (closed loop, pick-and-place) — $RUN/closed_loop/table.md"
cat $RUN/closed_loop/table.md
echo "main job done in $(( $(date +%s) - start )) s"
