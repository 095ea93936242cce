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
    "data.validation.benchmark.events.duration_s=12",  # the open-loop benchmark flights, as short
    "data.validation.benchmark.shift.duration_s=8",
]


def cli(script: str, *args: str, root: Path, check: bool = True, timeout: int = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "WANDB_MODE": "offline", "WANDB_SILENT": "true", "AERMANI_ROOT": str(root),
           "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0"}
    proc = subprocess.run([sys.executable, str(ROOT / script), *args, f"data.root={root}/datasets"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"{script} {' '.join(args)} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n"
                             f"{proc.stderr[-5000:]}")
    return proc


@pytest.fixture(scope="session")
def cli_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("aermani_cli")


@pytest.fixture(autouse=True)
def same_global_state():
    """Every test starts from the same global RNG states and leaves torch's thread count as it found it, so no
    result depends on which tests ran before (tests seed their own inputs too; this is the net under them: an
    in-process train() seeds every global RNG, a backend may set threads)."""
    import random

    import numpy as np
    import torch

    threads = torch.get_num_threads()
    random.seed(0)
    np.random.seed(0)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(threads)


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
    """One option of a config group as the commands compose it (its schema's defaults, then the file), resolved, e.g.
    conf_yaml("sim/default.yaml")."""
    from omegaconf import OmegaConf

    group, option = name.removesuffix(".yaml").split("/")
    primary = "train" if group == "model" else "eval"
    return OmegaConf.to_container(compose_config(primary, [f"{group}={option}"])[group], resolve=True)


def compose_config(name: str, overrides: list[str] = (), hydra: bool = False):
    """A primary config of conf/ ("train", "eval") composed by Hydra with these overrides, as the commands do
    (``hydra``: with the hydra node, e.g. an experiment's sweep)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        return compose(name, overrides=list(overrides), return_hydra_config=hydra)


def product_closed_loop_config(*overrides: str, **fields) -> dict:
    """The closed-loop protocol exactly as `evaluate.py eval=closed_loop <overrides>` composes it (eval, controller,
    mission, sim); ``fields`` then replace top-level entries, a ``mission`` dict updating the mission's."""
    from aermani.eval.evaluate import closed_loop_config

    cfg = closed_loop_config(compose_config("eval", ["eval=closed_loop", "model=none", *overrides]))
    cfg["mission"].update(fields.pop("mission", {}))
    cfg.update(fields)
    return cfg
