"""data.collection=onpolicy (data/onpolicy.py, eval/onpolicy_flights.py): refusals in one line, round 0 the paper's
data bit for bit, a round's flights labelled as the PID flights are, reproducible by seed, and one round through the
real commands."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aermani.data import collect, onpolicy, sim_source
from aermani.data import config as dcfg
from conftest import ROOT, TINY_DATA, cli

PAPER_KEY = "edd422d0b4e89f52"  # experiments/results/benchmark.md
# TINY_DATA as a data config (the tests' tiny flights: 3 x 12 s)
SMALL = {"flight_s": 12, "validation": {"duration_s": 8}, "segment_s": 4, "processes": 1}


def _key(c: dict) -> str:
    return dcfg.cache_key(sim_source.with_sim_params(dcfg.resolve(c)))


def _round(root: Path, predictors: list, **kw) -> dict:
    return {**SMALL, "root": str(root), "collection": "onpolicy",
            "onpolicy": {"predictors": [str(p) for p in predictors]}, **kw}


@pytest.fixture(scope="module")
def round0(tmp_path_factory) -> Path:
    """A window ridge fitted (closed form) on the tiny PID flights through train.py: round 0's predictor."""
    pytest.importorskip("aermani.sim.vehicle")
    root = tmp_path_factory.mktemp("onpolicy")
    cli("train.py", "model=linear", "model.config.inputs=window", "logger=none", "threads=1", *TINY_DATA,
        f"hydra.run.dir={root}/r0", root=root)
    return root


def test_the_option_and_its_section_leave_the_paper_key_alone(tmp_path):
    """collection=pid keys the published dataset whatever the onpolicy section says; the round before a
    one-predictor round is that pid config (the same key)."""
    fake = tmp_path / "p"
    fake.mkdir()
    for name in onpolicy.ARTIFACT_FILES:
        (fake / name).write_bytes(b"weights")
    assert _key({}) == _key({"onpolicy": {"predictors": [str(fake)], "h_filter_hz": None}}) == PAPER_KEY
    one = dcfg.resolve({"collection": "onpolicy", "onpolicy": {"predictors": [str(fake)]}})
    assert _key(onpolicy.previous_round(one)) == PAPER_KEY
    assert _key(one) != PAPER_KEY
    # the predictor enters by its bytes, not its path
    moved = tmp_path / "q"
    moved.mkdir()
    for name in onpolicy.ARTIFACT_FILES:
        (moved / name).write_bytes(b"weights")
    assert _key({"collection": "onpolicy", "onpolicy": {"predictors": [str(moved)]}}) == _key(one)
    (moved / "model.safetensors").write_bytes(b"retrained")
    assert _key({"collection": "onpolicy", "onpolicy": {"predictors": [str(moved)]}}) != _key(one)
    assert _key({"collection": "onpolicy", "onpolicy": {"predictors": [str(fake)], "h_filter_hz": None}}) != _key(one)


def test_the_guards_default_to_the_closed_loops():
    from aermani.eval.closed_loop import ClosedLoopConfig
    from aermani.runtime.predictor_options import PredictorOptions

    o = dcfg.OnPolicyConfig()
    assert o.h_filter_hz == ClosedLoopConfig().h_filter_hz and o.clip_frames_std == PredictorOptions().clip_frames_std


@pytest.mark.parametrize("kw, message", [
    ({"collection": "dagger"}, "data.collection='dagger'; allowed: pid, excite, onpolicy$"),
    ({"collection": "onpolicy"}, r"data.onpolicy.predictors=\[\]: list the predictor folders of rounds 0..r-1"),
    ({"collection": "onpolicy", "onpolicy": {"predictors": ["/nowhere/predictor"]}},
     "data.onpolicy.predictors holds '/nowhere/predictor': not a predictor folder"),
    ({"collection": "onpolicy", "onpolicy": {"predictors": ["P"], "h_filter_hz": 0}},
     "data.onpolicy.h_filter_hz=0: null or > 0 Hz"),
    ({"collection": "onpolicy", "onpolicy": {"predictors": ["P"], "clip_frames_std": -1}},
     "data.onpolicy.clip_frames_std=-1: null or > 0"),
    ({"collection": "onpolicy", "onpolicy": {"predictors": ["P"], "drop_before_failure_s": -1}},
     "data.onpolicy.drop_before_failure_s=-1: must be >= 0 s"),
    ({"collection": "onpolicy", "onpolicy": {"predictors": ["P"], "flight_s": 400}},
     r"data.onpolicy.flight_s=400: null or in \(0, data.flight_s = 300\] s"),
    ({"collection": "onpolicy", "source": "csv", "path": "x.csv"}, "data source 'csv' allows collection 'pid' only"),
])
def test_bad_values_are_refused_in_one_line(kw, message, tmp_path):
    if "P" in str(kw):  # a real predictor folder, so that only the bad value is refused
        for name in onpolicy.ARTIFACT_FILES:
            (tmp_path / name).write_bytes(b"x")
        kw = json.loads(json.dumps(kw).replace('"P"', json.dumps(str(tmp_path))))
    with pytest.raises(ValueError, match=message) as e:
        dcfg.resolve(kw)
    assert "\n" not in str(e.value)


def test_training_refuses_an_onpolicy_set_nobody_flew(round0, tmp_path):
    """The data layer cannot fly a learned model: without the cached round it says which command makes it, before
    any flight."""
    c = _round(tmp_path / "datasets", [round0 / "r0" / "predictor"])
    for load in (sim_source.load_or_generate, sim_source.check_before_work):
        with pytest.raises(ValueError, match="^data.collection=onpolicy: no cached dataset at .*python -m "
                                             "aermani.eval.onpolicy_flights") as e:
            load(c)
        assert "\n" not in str(e.value)
    assert not (tmp_path / "datasets").exists()


def test_the_flights_command_refuses_another_protocol(tmp_path, capsys):
    from aermani.eval.onpolicy_flights import main

    assert main(["data.collection=pid", f"data.root={tmp_path}"]) == 2
    assert capsys.readouterr().err.strip() == ("error: data.collection='pid': this command flies "
                                               "data.collection=onpolicy (the other protocols: python -m "
                                               "aermani.data.generate)")
    assert not list(tmp_path.iterdir())


def test_an_affine_predictor_is_refused(tmp_path):
    """On-policy flights fly a plain H_hat: a control-affine artifact is refused in one line before any flight."""
    import torch

    from aermani.data.normalization import Normalizer
    from aermani.eval.onpolicy_flights import load_predictor
    from aermani.models.base import WindowSpec, build_model
    from aermani.runtime.artifact import save_artifact
    from aermani.vehicle import arm_vehicle

    spec = WindowSpec(history=3, horizon=2, **arm_vehicle().window_dims())
    f, d = spec.frame_dim, spec.h_dim
    norm = Normalizer(torch.zeros(f), torch.ones(f), torch.zeros(d), torch.ones(d))
    model = build_model("mlp", spec, residual="affine", hidden=[8])
    path = save_artifact(tmp_path / "predictor", model, norm, spec, {"trained_steps": 1, "prepared": True})
    with pytest.raises(ValueError, match="control-affine model .*fly a plain H_hat only") as e:
        load_predictor(path, dict(dcfg.OnPolicyConfig().__dict__))
    assert "\n" not in str(e.value)


def test_a_round_is_round_0_plus_flights_labelled_as_the_pid_ones(round0):
    """Round 1 holds round 0 (the PID set) bit for bit, then one flight per payload condition flown by the learned
    loop on the same paths, each labelled by the PID flights' label function; the meta says how each flight ended."""
    root = round0 / "datasets"
    pid = sim_source.load_or_generate({**SMALL, "root": str(root)})
    r1 = sim_source.load_or_generate(_round(root, [round0 / "r0" / "predictor"]), generator=_generator())
    n = len(pid.train["t"])
    for k in pid.train:
        assert np.array_equal(r1.train[k][:n], pid.train[k]), k
    for k in pid.validation:
        assert np.array_equal(r1.validation[k], pid.validation[k]), k
    flown = [f for f in r1.meta["flights"] if f.get("mode") == "onpolicy"]
    assert [f["flight"] for f in flown] == [3, 4, 5] and all(f["round"] == 1 for f in flown)
    assert sum(f["samples"] for f in flown) == len(r1.train["t"]) - n > 0
    new = {k: v[n:] for k, v in r1.train.items()}
    assert new["segment"][0] == pid.train["segment"][-1] + 1
    assert not np.array_equal(new["tau"][: n // 3], pid.train["tau"][: n // 3])  # another controller flew them
    c = sim_source.with_sim_params(dcfg.resolve({**SMALL, "root": str(root)}))
    for f in np.unique(new["flight"]):
        rows = new["flight"] == f
        arrays = {k: v[rows] for k, v in new.items() if k not in ("H", "chi_ddot", "H_true", "chi_ddot_true",
                                                                 "segment")}
        relabelled = collect.add_labels(arrays, c, int(new["segment"][rows][0]))
        for k in ("H", "chi_ddot", "H_true", "segment"):
            assert np.array_equal(relabelled[k], new[k][rows]), (f, k)
    for f in flown:
        assert f["failed"] in (True, False) and (f["failed"] or f["samples"] == 1200)


def test_a_failing_flight_is_cut_before_the_failure(tmp_path):
    """A controller that flips the vehicle: the flight ends at the envelope check, its log cut drop_s before."""
    pytest.importorskip("aermani.sim.vehicle")
    c = sim_source.with_sim_params(dcfg.resolve({**SMALL, "root": str(tmp_path)}))
    job = collect._jobs(c)[0]

    def flip(job, c, params, dt_c):  # the PID's own command, its roll torque replaced by 3 N m from 2 s on
        command, inner = collect._controller(job, c, params, dt_c)
        step = [0]

        def tilted(*state):
            tau = np.array(command(*state), float)
            step[0] += 1
            tau[3] = 3.0 if step[0] * dt_c > 2.0 else tau[3]
            return tau

        return tilted, inner

    outcome = {"drop_s": 0.5}
    log = collect.fly(job, c, controller=flip, outcome=outcome)
    assert outcome["failed"] and "left the flight envelope" in outcome["failure"]
    assert len(log["t"]) == outcome["kept_samples"] and 2 < outcome["t_fail"] < 12
    assert log["t"][-1] <= outcome["t_fail"] - 0.5 + 1e-9 and len(log["t"]) >= 150
    assert not collect._outside_envelope(log["chi_true"]).any()
    with pytest.raises(RuntimeError, match="left the flight envelope"):  # without an outcome: refused as before
        collect.fly(job, c, controller=flip)


@pytest.mark.slow  # four closed-loop generations, ~40 s; the default suite's determinism checks are test_collection's
def test_a_round_is_reproduced_by_its_seed(round0, tmp_path):
    p = [round0 / "r0" / "predictor"]
    a = sim_source.load_or_generate(_round(tmp_path / "a", p), generator=_generator())
    b = sim_source.load_or_generate(_round(tmp_path / "b", p), generator=_generator())
    other = sim_source.load_or_generate(_round(tmp_path / "c", p, seed=1), generator=_generator())
    assert (a.path / "train.npz").read_bytes() == (b.path / "train.npz").read_bytes()
    assert not np.array_equal(a.train["tau"], other.train["tau"][: len(a.train["tau"])])
    short = sim_source.load_or_generate(_round(tmp_path / "d", p, onpolicy={"predictors": [str(p[0])], "flight_s": 5}),
                                        generator=_generator())
    n = len(a.train["t"]) - sum(f["samples"] for f in a.meta["flights"] if f.get("mode") == "onpolicy")
    for k in short.train:  # the first 5 s of each path: its flights' first samples when they flew through
        assert np.array_equal(short.train[k][:n], a.train[k][:n]), k
    flown = [f for f in short.meta["flights"] if f.get("mode") == "onpolicy"]
    assert all(f["duration_s"] == 5 and (f["failed"] or f["samples"] == 500) for f in flown)


def test_one_round_through_the_commands(round0):
    """round 0's predictor -> python -m aermani.eval.onpolicy_flights -> train.py on round 1: the second round's
    set is the first's plus three flights, and the training run records it."""
    p0 = round0 / "r0" / "predictor"
    data = ["data.collection=onpolicy", f"data.onpolicy.predictors=[{p0}]"]
    env = {**os.environ, "AERMANI_ROOT": str(round0), "OMP_NUM_THREADS": "1"}
    root = round0 / "cli"  # a dataset root of its own: the command flies the round, the PID set first
    out = subprocess.run([sys.executable, "-m", "aermani.eval.onpolicy_flights", *data, *TINY_DATA,
                          f"data.root={root}/datasets"], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.count("round 1 flight") == 3
    key = out.stdout.split("key")[1].split()[0]
    r1 = sim_source.load_or_generate(_round(root / "datasets", [p0]))  # cached: no generator needed
    assert r1.meta["cache_key"] == key and r1.meta["base_cache_key"] == _key({**SMALL, "root": str(root)})
    cli("train.py", "model=linear", "model.config.inputs=window", "logger=none", "threads=1", *TINY_DATA, *data,
        f"hydra.run.dir={root}/r1", root=root)
    trained_on = json.loads((root / "r1" / "predictor" / "config.json").read_text())["meta"]["data_key"]
    from aermani.data.store import content_key

    assert trained_on == content_key(r1)


def _generator():
    from aermani.eval.onpolicy_flights import generate

    return generate
