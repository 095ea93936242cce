"""Table II flights in worker processes: the same per-trial results as the serial run, in the same order."""

from __future__ import annotations

import csv
import math

import numpy as np
import torch

from aermani.control.nominal import NominalResidual
from aermani.conventions import DATA_SCHEMA
from aermani.data.normalization import Normalizer
from aermani.eval.closed_loop import run_closed_loop
from aermani.models.base import WindowSpec, build_model
from aermani.runtime.artifact import save_artifact
from aermani.vehicle import arm_vehicle

TIMING = ("wall_s",)  # per-trial fields that measure the machine, not the flight


def _gp_predictor(path):
    """A small GP artifact: a learned predictor whose torch numerics run inside the workers."""
    torch.manual_seed(0)
    arm = arm_vehicle()
    spec = WindowSpec(**arm.window_dims())
    model = build_model("gp", spec, num_inducing=8)
    frames, H = 0.1 * torch.randn(64, spec.history + 1, spec.frame_dim), 0.1 * torch.randn(64, spec.horizon, spec.h_dim)
    model.prepare(frames, H, num_train=64)
    model.loss(frames, H)  # initializes q(u), as training does
    # H_hat stays within 1% of the nominal residual at rest (the vehicle's weight and the arm's), so it can fly.
    hover = NominalResidual()(np.zeros(arm.chi_dim))
    norm = Normalizer(np.zeros(spec.frame_dim), np.full(spec.frame_dim, 10.0), hover, np.full(spec.h_dim, 0.01))
    return save_artifact(path, model.eval(), norm, spec, {"schema": DATA_SCHEMA, "trained_steps": 1})


def _rows(out_dir) -> list[dict]:
    with open(out_dir / "closed_loop_trials.csv") as f:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(f)]


def test_parallel_flights_equal_the_serial_run(tmp_path):
    predictor = _gp_predictor(tmp_path / "gp")
    cfg = {"payloads_g": [300, 500], "speeds": [1.0], "trials": 2, "plots": False, "progress": False,
           "mission": {"truncate_after": "grasp"}}
    metrics = {}
    for workers in (1, 2):
        metrics[workers] = run_closed_loop({**cfg, "workers": workers}, predictor=str(predictor),
                                           out_dir=tmp_path / f"w{workers}")
    serial, parallel = _rows(tmp_path / "w1"), _rows(tmp_path / "w2")
    assert len(serial) == 4 and [r["seed"] for r in serial] == ["0", "1", "0", "1"]
    assert serial == parallel  # every score, failure and event time, as written, in the same order
    assert any(r["failed"] == "False" for r in serial)
    measured = ("closed_loop/wall_s", "closed_loop/latency_ms_p50", "closed_loop/latency_ms_p99")
    for key, value in metrics[1].items():
        if key not in measured:
            other = metrics[2][key]
            assert value == other or (math.isnan(value) and math.isnan(other)), key
