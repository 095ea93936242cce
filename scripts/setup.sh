#!/usr/bin/env bash
# Create .venv and install aermani with everything its tests, sweeps and exports need.
# Idempotent: a second run only checks. Needs Python >= 3.10 and pip, nothing else.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
# The CPU wheel first: a plain `torch` would pull a multi-GB CUDA build. On a GPU machine set TORCH_SPEC.
.venv/bin/python -m pip install -q "${TORCH_SPEC:-torch==2.13.0}"
.venv/bin/python -m pip install -q -e ".[dev,sweep,export]"
echo "aermani installed in .venv ($(.venv/bin/python -c 'import torch; print("torch", torch.__version__)'))"
