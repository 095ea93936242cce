"""accel=auto|off, the speed wing's one user-facing switch (aermani.accel.switch): auto leaves every speed setting as
configured (today's defaults), off writes the reference paths over them; through the real command line, off trains
on the models' own layers and draws with the model's own reverse process, auto trains the same model to float32
rounding, and a bad value is refused in one line."""

from __future__ import annotations

import json

import pytest
from omegaconf import OmegaConf

from aermani.accel.switch import apply_accel
from aermani.models.diffusion_config import DiffusionConfig
from aermani.runtime.predictor_options import PredictorOptions
from conftest import TINY_DATA, cli, compose_config

REFERENCE_LAYERS = "train_path=reference: the loss runs through the models' own layers"
OWN_LOOP = "diffusion draws: the model's own reverse process (backend eager)"


def test_auto_changes_no_setting_and_those_settings_are_the_schemas_defaults():
    for name, overrides in (("train", ["callbacks=closed_loop_score"]), ("train", ["model=mlp"]), ("eval", [])):
        cfg = compose_config(name, overrides)
        assert cfg.accel.mode == "auto"  # the default
        before = OmegaConf.to_container(cfg, resolve=False)
        assert apply_accel(cfg) == [] and OmegaConf.to_container(cfg, resolve=False) == before
    train = compose_config("train", ["callbacks=closed_loop_score"])
    assert train.model.config.train_path == DiffusionConfig().train_path
    assert train.callbacks.closed_loop_score.runner.predictor.backend == PredictorOptions().backend
    assert compose_config("eval").predictor.backend == PredictorOptions().backend
    assert train.model.val_backend == "auto"  # conf/model/_module.yaml


def test_off_writes_the_reference_paths_over_every_node_that_holds_a_speed_setting():
    train = compose_config("train", ["accel=off", "callbacks=closed_loop_score", "model.config.train_path=fast",
                                     "model.val_backend=native"])
    assert apply_accel(train) == ["callbacks.closed_loop_score.runner.predictor.backend=eager",
                                  "model.config.train_path=reference", "model.val_backend=eager"]
    assert train.model.config.train_path == "reference" and train.model.val_backend == "eager"
    assert train.callbacks.closed_loop_score.runner.predictor.backend == "eager"
    assert apply_accel(compose_config("train", ["accel=off", "model=mlp"])) == ["model.val_backend=eager"]
    gpt2 = compose_config("train", ["accel=off", "model=gpt2"])  # its loss's GELU: torch's, not the C++ pass
    assert sorted(apply_accel(gpt2)) == ["model.config.train_path=reference", "model.val_backend=eager"]
    evaluation = compose_config("eval", ["accel=off", "predictor.backend=torchscript"])
    assert apply_accel(evaluation) == ["predictor.backend=eager"] and evaluation.predictor.backend == "eager"
    assert apply_accel(compose_config("eval", ["accel=off", "model=none"])) == ["predictor.backend=eager"]


@pytest.mark.parametrize("script", ["train.py", "evaluate.py"])
@pytest.mark.parametrize("override,line", [
    ("accel=fast", "error: accel=fast: no such option; allowed: auto, off"),
    ("accel.mode=fast", "error: Error merging override accel.mode=fast; Invalid value 'fast', expected one of "
                        "[auto, off]"),
])
def test_a_bad_accel_is_refused_in_one_line_naming_it_and_the_allowed(script, override, line, tmp_path):
    proc = cli(script, override, root=tmp_path, check=False)
    assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [line]


@pytest.fixture(scope="module")
def switched(cli_root):
    """regime_diffusion's fast_dev_run under accel=auto (job 0) and accel=off (job 1), one multirun."""
    sweep = cli_root / "accel"
    cli("train.py", "-m", "accel=auto,off", "model=regime_diffusion", "debug=fdr", *TINY_DATA,
        f"hydra.sweep.dir={sweep}", "hydra.sweep.subdir=${hydra.job.num}", root=cli_root)
    return {"auto": sweep / "0", "off": sweep / "1"}


def test_off_trains_on_the_models_own_layers_and_validates_with_their_own_loop(switched):
    from aermani.runtime.artifact import load_artifact

    log = {mode: (run / "train.log").read_text() for mode, run in switched.items()}
    assert "accel=off: the reference paths (model.config.train_path=reference, model.val_backend=eager)" in log["off"]
    assert REFERENCE_LAYERS in log["off"] and OWN_LOOP in log["off"]
    assert "predictor backend:" not in log["off"]  # no accelerated backend was resolved
    assert "accel=off" not in log["auto"] and REFERENCE_LAYERS not in log["auto"] and OWN_LOOP not in log["auto"]
    assert "predictor backend:" in log["auto"]  # validation drew through the fastest backend here (auto)
    configs = {mode: load_artifact(run / "predictor").model.config for mode, run in switched.items()}
    assert configs["off"]["train_path"] == "reference" and configs["auto"]["train_path"] == "fused"
    assert {k: v for k, v in configs["off"].items() if k != "train_path"} == \
        {k: v for k, v in configs["auto"].items() if k != "train_path"}
    # the same function on both paths: the same score to float32 rounding after the same step from the same weights
    score = {mode: json.loads((run / "metrics.json").read_text())["val/rmse_norm"] for mode, run in switched.items()}
    assert score["off"] == pytest.approx(score["auto"], rel=1e-3)


def test_off_evaluates_with_the_models_own_reverse_process(switched, cli_root):
    runs = {}
    for mode in ("auto", "off"):
        out = runs[mode] = cli_root / f"accel_eval_{mode}"
        cli("evaluate.py", "eval=open_loop", f"ckpt_path={switched['off'] / 'predictor'}", *TINY_DATA,
            f"accel={mode}", "eval.n_samples=2", "eval.point_samples=2", "eval.benchmark=false", "eval.plots=false",
            f"hydra.run.dir={out}", root=cli_root)
    log = {mode: (out / "eval.log").read_text() for mode, out in runs.items()}
    assert "accel=off: the reference paths (predictor.backend=eager)" in log["off"] and OWN_LOOP in log["off"]
    assert OWN_LOOP not in log["auto"] and "predictor backend:" in log["auto"]
    score = {mode: json.loads((out / "metrics.json").read_text())["open_loop/rmse_norm"] for mode, out in runs.items()}
    assert score["off"] == pytest.approx(score["auto"], rel=1e-4)  # the same draws to float32 rounding
