"""The evaluation seam (eval/runner.py): the eval node's _target_ chooses the runner, the checkpoint is loaded and the
protocol validated once, bad runners and settings are one line; the training callback flies the same runner."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest
import torch

from aermani.eval.closed_loop import ClosedLoopRunner
from aermani.eval.open_loop import OpenLoopRunner
from aermani.eval.runner import build_runner
from conftest import TINY_DATA, cli, compose_config

SHORT_FLIGHT = ["eval.trials=1", "eval.payloads_g=[300]", "eval.speeds=[1.0]", "eval.plots=false",
                "eval.progress=false", "mission.truncate_after=takeoff"]


class RecordingRunner:
    """A user's own runner: built from the eval node like the shipped ones, it records what it was handed."""

    handed: ClassVar[list] = []

    def __init__(self, out_dir=None, **settings):
        self.name, self.settings, self.out_dir = "recorded", settings, out_dir

    def check(self, predictor) -> None:
        RecordingRunner.handed.append(("check", predictor))

    def run(self, predictor) -> dict:
        RecordingRunner.handed.append(("run", predictor))
        return {"recorded/score": 1.5, "recorded/n_samples": self.settings["n_samples"]}


@pytest.fixture
def mlp_checkpoint(tmp_path) -> Path:
    """An untrained MLP artifact of the arm, on the simulated data's schema (its normalizer holds the vehicle at
    rest, so it flies a takeoff)."""
    from aermani.control.nominal import NominalResidual
    from aermani.conventions import DATA_SCHEMA
    from aermani.data.normalization import Normalizer
    from aermani.models.base import WindowSpec, build_model
    from aermani.runtime.artifact import save_artifact
    from aermani.vehicle import arm_vehicle

    torch.manual_seed(0)
    arm = arm_vehicle()
    spec = WindowSpec(**arm.window_dims())
    hover = NominalResidual()(np.zeros(arm.chi_dim))
    norm = Normalizer(np.zeros(spec.frame_dim), np.full(spec.frame_dim, 10.0), hover, np.full(spec.h_dim, 0.01))
    return save_artifact(tmp_path / "mlp", build_model("mlp", spec).eval(), norm, spec,
                         {"schema": DATA_SCHEMA, "trained_steps": 1})


def test_the_eval_node_target_chooses_the_runner(tmp_path):
    built = {name: build_runner(compose_config("eval", [f"eval={name}", "model=none"]).eval)
             for name in ("open_loop", "closed_loop")}
    assert type(built["open_loop"]) is OpenLoopRunner and type(built["closed_loop"]) is ClosedLoopRunner
    assert built["closed_loop"].cfg.trials == 10 and built["open_loop"].cfg.point_samples == 16
    # the run's groups reach the runner through the node: a changed controller, seed and window
    cfg = compose_config("eval", ["eval=closed_loop", "model=none", "controller=asmc_integral", "seed=7"])
    closed = build_runner(cfg.eval)
    assert closed.cfg.controller["integral"] is True and closed.cfg.seed == 7
    assert build_runner(compose_config("eval", ["window.history=4"]).eval).cfg.window["history"] == 4


def test_evaluate_hands_the_loaded_checkpoint_to_whatever_runner_the_target_names(tmp_path, mlp_checkpoint):
    from aermani.eval.evaluate import evaluate
    from aermani.runtime.artifact import Artifact

    RecordingRunner.handed = []
    cfg = compose_config("eval", ["eval=open_loop", "eval._target_=test_runners.RecordingRunner", "eval.n_samples=3",
                                  f"ckpt_path={mlp_checkpoint}", f"paths.output_dir={tmp_path / 'run'}",
                                  "logger=none"])
    metrics = evaluate(cfg)
    assert metrics == {"recorded/score": 1.5, "recorded/n_samples": 3}
    assert json.loads((tmp_path / "run" / "metrics.json").read_text()) == metrics
    (check, checked), (run, ran) = RecordingRunner.handed
    assert (check, run) == ("check", "run") and checked is ran and isinstance(ran, Artifact)
    assert ran.model_name == "mlp"


@pytest.fixture
def counted_loads(monkeypatch, tmp_path):
    """Every checkpoint read (an artifact folder or a file) and closed-loop validation, counted in a file, so forked
    flight workers count too."""
    from aermani.eval import closed_loop
    from aermani.runtime import artifact

    log = tmp_path / "calls.txt"

    def counted(fn, name):
        def call(*args, **kwargs):
            with open(log, "a") as f:
                f.write(name + "\n")
            return fn(*args, **kwargs)
        return call

    for name in ("read_checkpoint", "read_pretrained"):
        monkeypatch.setattr(artifact, name, counted(getattr(artifact, name), "read"))
    monkeypatch.setattr(closed_loop, "validate", counted(closed_loop.validate, "validate"))
    return lambda: log.read_text().split() if log.exists() else []


@pytest.mark.parametrize("eval_name", ["open_loop", "closed_loop"])
def test_the_checkpoint_is_read_once_and_the_protocol_validated_once(tmp_path, mlp_checkpoint, counted_loads,
                                                                      cli_root, eval_name):
    """As evaluate.py runs: the checks (which build the runner and load the checkpoint), then the evaluation with
    what they prepared; the closed loop on two worker processes."""
    from aermani.eval.checks import check_evaluation
    from aermani.eval.evaluate import evaluate

    protocol = (["eval.benchmark=false", "eval.plots=false", "eval.n_samples=2", "eval.point_samples=2",
                 "eval.window_stride=50", *TINY_DATA, f"data.root={cli_root}/datasets"] if eval_name == "open_loop"
                else [*SHORT_FLIGHT, "eval.trials=2", "eval.workers=2"])
    cfg = compose_config("eval", [f"eval={eval_name}", f"ckpt_path={mlp_checkpoint}", *protocol,
                                  f"paths.output_dir={tmp_path / 'run'}", "logger=none"])
    metrics = evaluate(cfg, check_evaluation(cfg))
    assert metrics[f"{eval_name}/rmse_norm" if eval_name == "open_loop" else "closed_loop/trials"] > 0
    assert counted_loads().count("read") == 1
    assert counted_loads().count("validate") == (1 if eval_name == "closed_loop" else 0)


def _refusal(script: str, *args: str, root: Path) -> str:
    proc = cli(script, *args, root=root, check=False)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), proc.stderr[-3000:]
    return lines[0]


@pytest.mark.parametrize("override, named", [
    ("eval._target_=aermani.eval.nowhere.Runner", "eval._target_='aermani.eval.nowhere.Runner' cannot be imported"),
    ("eval._target_=collections.OrderedDict", "eval._target_='collections.OrderedDict' is not a runner"),
    ("eval._target_=aermani.eval.closed_loop.ClosedLoopRunner", "unknown closed_loop keys ['batch_size'"),
    ("eval.point_samples=0", "eval.point_samples must be >= 1, got 0"),
])
def test_a_bad_runner_or_runner_setting_is_one_line(tmp_path, override, named):
    line = _refusal("evaluate.py", "eval=open_loop", "model=none", override, f"hydra.run.dir={tmp_path / 'run'}",
                    root=tmp_path)
    assert named in line, line
    assert not (tmp_path / "datasets").exists() and not (tmp_path / "run" / "metrics.json").exists()


def test_a_bad_closed_loop_score_setting_is_one_line_before_training(tmp_path):
    from aermani.errors import UserError
    from aermani.training.run import train

    line = _refusal("train.py", "model=mlp", "callbacks=closed_loop_score", "logger=none",
                    "callbacks.closed_loop_score.every_n_validations=0", f"hydra.run.dir={tmp_path / 'run'}",
                    root=tmp_path)
    assert "callbacks.closed_loop_score.every_n_validations=0" in line, line
    nanobench = ["data=nanobench", "data.path=tests/data/nanobench", "data.split=controller"]  # a Crazyflie's logs
    for overrides, named in ((["callbacks.closed_loop_score.runner.trials=0"], "closed_loop.trials and workers"),
                             (["callbacks.closed_loop_score.runner._target_=nowhere.Runner"],
                              "callbacks.closed_loop_score.runner._target_='nowhere.Runner' cannot be imported"),
                             (nanobench, "the training data (data.vehicle) is vehicle 'crazyflie'")):
        cfg = compose_config("train", ["model=mlp", "callbacks=closed_loop_score", *overrides, "logger=none",
                                       f"data.root={tmp_path}/datasets", f"paths.output_dir={tmp_path / 'run'}"])
        with pytest.raises(UserError, match=re.escape(named)):
            train(cfg)
    assert not (tmp_path / "datasets").exists() and not (tmp_path / "run" / "checkpoints").exists()


def _score_rows(run: Path) -> dict:
    with open(run / "csv" / "metrics.csv", newline="") as f:
        return {int(r["step"]): float(r["val/closed_loop_rmse"]) for r in csv.DictReader(f)
                if r.get("val/closed_loop_rmse")}


def test_closed_loop_score_callback_scores_every_n_validations_and_leaves_training_alone(cli_root):
    """Validations after steps 2, 4, 6 of a fit with every_n_validations=2: flights after the 1st and 3rd and at
    the final validation; the best score's checkpoint is kept; the weights are those of the same run without it."""
    from aermani.runtime.artifact import load_artifact

    common = ["model=mlp", "logger=csv", *TINY_DATA, "trainer.max_steps=6", "trainer.val_check_interval=2",
              "trainer.limit_val_batches=1"]
    scored, plain = cli_root / "closed_loop_score", cli_root / "closed_loop_score_off"
    cli("train.py", *common, "callbacks=closed_loop_score", "callbacks.closed_loop_score.every_n_validations=2",
        "callbacks.closed_loop_score.runner.trials=1", "callbacks.closed_loop_score.runner.mission.truncate_after="
        "takeoff", f"hydra.run.dir={scored}", root=cli_root)
    cli("train.py", *common, f"hydra.run.dir={plain}", root=cli_root)

    rows = _score_rows(scored)
    assert sorted(rows) == [1, 5, 6]  # Lightning's CSV step of the validations after steps 2 and 6, then the final
    metrics = json.loads((scored / "metrics.json").read_text())
    assert metrics["val/closed_loop_rmse"] == pytest.approx(rows[6]) and 0 < rows[6] < 1.0
    assert metrics["val/closed_loop_failures"] == 0
    best = torch.load(scored / "checkpoints" / "closed_loop_best.ckpt", weights_only=False)
    assert best["global_step"] in (2, 6)
    assert not _score_rows(plain) and not (plain / "checkpoints" / "closed_loop_best.ckpt").exists()
    a, b = (load_artifact(run / "predictor").model.state_dict() for run in (scored, plain))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert metrics["val/rmse_norm"] == json.loads((plain / "metrics.json").read_text())["val/rmse_norm"]
