"""experiments/bench_sim.py takes train.py's config: Hydra overrides reach the simulated flight."""

from __future__ import annotations

import subprocess
import sys

from conftest import ROOT, conf_yaml

from experiments import bench_sim


def test_the_flight_is_the_composed_config_with_wind_on():
    c = bench_sim.flight_config([])
    assert c["sim"]["effects"] == {**conf_yaml("sim/default.yaml")["effects"], "wind": True}
    assert c["sim"]["physics_hz"] == conf_yaml("data/sim.yaml")["physics_hz"]
    c = bench_sim.flight_config(["sim.effects.wind=false", "data.physics_hz=800", "data.seed=3"])
    assert c["sim"]["effects"]["wind"] is False and c["sim"]["physics_hz"] == 800.0 and c["seed"] == 3


def test_an_override_changes_the_flown_result():
    base = bench_sim.run_once(2.0, bench_sim.flight_config([]))
    again = bench_sim.run_once(2.0, bench_sim.flight_config([]))
    other = bench_sim.run_once(2.0, bench_sim.flight_config(["data.physics_hz=800"]))
    assert base["physics_hz"] == 400.0 and other["physics_hz"] == 800.0
    assert base["pos_rmse_m"] == again["pos_rmse_m"] and base["final_z"] == again["final_z"]  # seeded
    assert (other["pos_rmse_m"], other["final_z"]) != (base["pos_rmse_m"], base["final_z"])


def _error_lines(*overrides: str) -> tuple[int, list[str]]:
    proc = subprocess.run([sys.executable, "-m", "experiments.bench_sim", "--sim-s", "1", *overrides], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    return proc.returncode, [ln for ln in proc.stderr.splitlines() if not ln.startswith("pybullet build time")]


def test_a_bad_override_is_one_line_saying_what_is_allowed():
    assert _error_lines("sim.bogus=1") == (2, ["error: Could not override 'sim.bogus'; To append to your config use "
                                               "+sim.bogus=1"])
    rc, lines = _error_lines("model=nope")
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("error: In 'train': Could not find 'model/nope'; ")
    options = ", ".join(sorted(f.stem for f in (ROOT / "conf" / "model").glob("*.yaml")))
    assert lines[0].endswith(f"Available options in 'model': {options}")
