"""Shared helpers: run the real command line on a tiny simulated dataset in a temp folder."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# A few seconds of flight per payload: enough windows for one batch of every model.
TINY_DATA = [
    "data.flight_s=12",
    "data.validation.duration_s=8",
    "data.segment_s=4",
    "data.batch_size=32",
]


def cli(script: str, *args: str, root: Path, check: bool = True, timeout: int = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "WANDB_MODE": "offline", "WANDB_SILENT": "true", "AERMANI_ROOT": str(root),
           "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0"}
    proc = subprocess.run([sys.executable, str(ROOT / script), *args, f"data.root={root}/datasets"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"{script} {' '.join(args)} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}")
    return proc


@pytest.fixture(scope="session")
def cli_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("aermani_cli")


@pytest.fixture
def one_thread():
    """Tiny models (GPyTorch's many small ops above all) run ~10x slower under intra-op threading on a
    busy 2-core box; restore the setting afterwards."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def conf_yaml(name: str) -> dict:
    """One file of conf/ as a dict, e.g. conf_yaml("sim/default.yaml")."""
    import yaml

    return yaml.safe_load((ROOT / "conf" / name).read_text()) or {}


def product_closed_loop_config(**overrides) -> dict:
    """The closed-loop protocol exactly as `evaluate.py eval=closed_loop` composes it from conf/ (eval, controller,
    mission, sim), with top-level keys overridden and `mission` entries merged."""
    cfg = conf_yaml("eval/closed_loop.yaml")
    cfg.update(controller=conf_yaml("controller/asmc.yaml"), mission=conf_yaml("mission/pick_place.yaml"),
               sim=conf_yaml("sim/default.yaml"))
    cfg["mission"].update(overrides.pop("mission", {}))
    cfg.update(overrides)
    return cfg
