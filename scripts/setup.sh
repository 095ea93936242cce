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
# torch first, from PyTorch's CPU index (README "Install"): from PyPI a plain `torch` on Linux is the CUDA build, with
# several GB of nvidia packages. A GPU machine: TORCH_INDEX=https://download.pytorch.org/whl/cu126 (TORCH_SPEC: version).
TORCH_INDEX=${TORCH_INDEX:-https://download.pytorch.org/whl/cpu}
.venv/bin/python -m pip install -q --index-url "$TORCH_INDEX" "${TORCH_SPEC:-torch==2.13.0}"
.venv/bin/python -m pip install -q -e ".[dev,sweep,export]"
if [[ "$TORCH_INDEX" == */cpu ]]; then  # the CPU install is what CI checks: no CUDA build, no nvidia packages
  .venv/bin/python - <<'EOF'
import importlib.metadata as md
import sys

import torch

gpu = sorted({d.metadata["Name"] for d in md.distributions()
              if d.metadata["Name"].lower().startswith(("nvidia-", "triton"))})
if torch.version.cuda is not None or gpu:
    sys.exit(f"error: the CPU install got torch {torch.__version__} (CUDA {torch.version.cuda}) and {gpu or 'no'} "
             "GPU packages")
EOF
fi
echo "aermani installed in .venv ($(.venv/bin/python -c 'import torch; print("torch", torch.__version__)'))"
