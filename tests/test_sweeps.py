"""Sweeps: hparams_search=optuna searches the chosen model family's space, a swept key the model lacks is one line
before any job, and a multirun tables its jobs (the zoo sweep's summary is checked in test_cli.py)."""

from __future__ import annotations

import csv

import pytest

from conftest import ROOT, TINY_DATA, cli

FAMILIES = sorted(p.stem for p in (ROOT / "conf" / "model").glob("*.yaml")
                  if p.stem != "none" and not p.stem.startswith("_"))  # _module: the options every model shares


def _compose(overrides):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        return compose("train", overrides=list(overrides), return_hydra_config=True)


@pytest.mark.parametrize("model", FAMILIES)
def test_every_model_family_has_an_optuna_space_of_its_own_keys(model):
    from aermani.sweep_params import search_space, unknown_keys

    cfg = _compose(["hparams_search=optuna", f"model={model}"])
    space = search_space(cfg)
    assert space and unknown_keys(cfg, space) == []
    if cfg.model.optimizer:  # trained families search their learning rate
        assert "model.optimizer.lr" in space


def test_a_swept_key_the_model_lacks_is_refused_in_one_line(tmp_path):
    proc = cli("train.py", "-m", "experiment=ablation_embed", "model=mlp", *TINY_DATA, root=tmp_path, check=False)
    assert proc.returncode == 2 and not (tmp_path / "datasets").exists()
    line, = proc.stderr.strip().splitlines()
    assert line.startswith("error: the sweep sets model.config.embed_dim, which model=mlp does not have")
    assert "model.config.lipschitz" in line  # what it does have


def test_optuna_searches_a_closed_form_family(tmp_path):
    sweep = tmp_path / "optuna"
    proc = cli("train.py", "-m", "hparams_search=optuna", "model=linear", "hydra.sweeper.n_trials=2", *TINY_DATA,
               f"hydra.sweep.dir={sweep}", root=tmp_path)
    assert "Best value:" in proc.stdout + proc.stderr
    with open(sweep / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and all("model.config.alpha=" in r["overrides"] for r in rows)
    assert all(float(r["val/rmse_norm"]) > 0 for r in rows)
