"""End-to-end runs through the real command line (train.py, evaluate.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from conftest import TINY_DATA, cli

MODELS = ["regime_diffusion", "diffusion", "mlp", "gp", "gpt2", "sysid"]


@pytest.fixture(scope="module")
def zoo_sweep(cli_root) -> Path:
    """One multirun over all six models with fast_dev_run: the smoke test every model goes through."""
    sweep = cli_root / "sweep"
    cli("train.py", "-m", f"model={','.join(MODELS)}", "debug=fdr", *TINY_DATA, f"hydra.sweep.dir={sweep}",
        "hydra.sweep.subdir=${model.name}", root=cli_root)
    return sweep


@pytest.mark.parametrize("model", MODELS)
def test_sweep_job_writes_metrics_and_predictor(zoo_sweep, model):
    job = zoo_sweep / model
    metrics = json.loads((job / "metrics.json").read_text())
    assert metrics["model/params"] > 0
    assert 0 < metrics["val/rmse_norm"] < 100
    assert all(f"val/rmse_norm/H{i}" in metrics for i in range(1, 9))
    assert (job / ".hydra" / "config.yaml").is_file()
    from aermani.runtime.artifact import load_artifact

    art = load_artifact(job / "predictor.pt")
    assert art.model_name == model and art.spec.history == 10


@pytest.mark.parametrize("model", MODELS)
def test_open_loop_eval_of_each_fast_dev_run_checkpoint(zoo_sweep, cli_root, model):
    out = cli_root / f"eval_{model}"
    cli("evaluate.py", "eval=open_loop", f"ckpt_path={zoo_sweep / model / 'predictor.pt'}", *TINY_DATA,
        "eval.n_samples=4", f"hydra.run.dir={out}", "logger=csv", root=cli_root)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["open_loop/rmse_norm"] > 0
    assert "| " + model in (out / "table.md").read_text()
    assert (out / "h_vs_hat.png").stat().st_size > 0
    assert ("open_loop/crps" in metrics) == (model in ("regime_diffusion", "diffusion", "gp"))


def test_resume_continues_global_step(cli_root):
    run = cli_root / "resume"
    common = ["model=mlp", "logger=csv", *TINY_DATA, f"hydra.run.dir={run}", "trainer.val_check_interval=3",
              "trainer.limit_val_batches=1"]
    cli("train.py", "trainer.max_steps=6", *common, root=cli_root)
    assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 6
    second = cli("train.py", "trainer.max_steps=9", *common, root=cli_root)
    assert "resuming from" in second.stdout + second.stderr
    assert json.loads((run / "metrics.json").read_text())["train/steps"] == 9
    from aermani.runtime.artifact import load_artifact

    assert load_artifact(run / "checkpoints" / "last.ckpt").meta["trained_steps"] == 9


@pytest.mark.parametrize(
    "override, message",
    [
        ("model=transformerx", "regime_diffusion"),  # Hydra lists the available options
        ("window.history=0", "L=0"),
        ("model.config.num_train_timesteps=0", "K"),
        ("model.config.embed_dim=0", "embed_dim"),
        ("window.horizon=5", "S=5"),
        ("data.batch_size=0", "batch_size"),
    ],
)
def test_bad_input_fails_before_any_work(cli_root, override, message):
    root = cli_root / "bad"
    proc = cli("train.py", override, "logger=csv", *TINY_DATA[:-1], root=root, check=False)
    assert proc.returncode != 0
    assert message in proc.stdout + proc.stderr
    assert not (root / "datasets").exists()  # nothing was generated
