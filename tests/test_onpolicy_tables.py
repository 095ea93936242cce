"""experiments/onpolicy_tables.py: the per-chain rows and the over-seeds rows of on-policy rounds, from run folders
laid out as experiments/onpolicy_rounds.sh lays them out."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from experiments import onpolicy_tables

H_STD = np.array([1.0, 2.0])


def _write(path: Path, metrics: dict) -> None:
    path.mkdir(parents=True, exist_ok=True)
    (path / "metrics.json").write_text(json.dumps(metrics))


def _open_loop(rmse: tuple[float, float], step1: tuple[float, float] | None = None) -> dict:
    m = {"open_loop/rmse_norm": 0.5}
    for prefix in ("open_loop", "open_loop_events", "open_loop_events_post", "open_loop_shift"):
        m.update({f"{prefix}/rmse/H{i + 1}": v for i, v in enumerate(rmse)})
        if step1:
            m.update({f"{prefix}_step1/rmse/H{i + 1}": v for i, v in enumerate(step1)})
    return m


def _closed_loop(rmse: float | None, failures: int, trials: int = 2) -> dict:
    return {"closed_loop/p300_v0.5/rmse_mean": rmse, "closed_loop/p300_v0.5/failures": failures,
            "closed_loop/p300_v0.5/trials": trials}


def _chain(out: Path, name: str, ol: dict, on: dict, off: dict | None = None) -> None:
    _write(out / "train" / name, {})
    _write(out / "open_loop" / name, ol)
    _write(out / "closed_loop_on" / name, on)
    if off is not None:
        _write(out / "closed_loop_off" / name, off)


def test_seeds_of_a_round_are_one_row_with_their_spread_and_summed_failures(tmp_path):
    _chain(tmp_path, "mlp_s0_r1", _open_loop((1.0, 2.0)), _closed_loop(0.02, 0), _closed_loop(0.5, 1))
    _chain(tmp_path, "mlp_s1_r1", _open_loop((3.0, 6.0)), _closed_loop(0.04, 0), _closed_loop(None, 2))
    _chain(tmp_path, "mlp_s0_r0", _open_loop((2.0, 2.0)), _closed_loop(0.06, 0))
    rows = {tuple(ln.split(" | ")[:2]): ln for ln in onpolicy_tables.by_model(tmp_path, H_STD).splitlines()[2:]}
    r1 = rows[("| mlp", "1")]
    # on the reference scale each run's columns are 1.0 and 3.0: mean 2, sample std sqrt(2)
    assert "| 2 | 2.000 ± 1.414 | 2.000 ± 1.414 |" in r1
    assert "p300_v0.5 0.030 ± 0.014 (0/4)" in r1
    assert "p300_v0.5 0.500 ± 0.000 (1 of 2) (3/4)" in r1  # the seed whose flights all failed has no RMSE
    assert rows[("| mlp", "0")].endswith("| p300_v0.5 0.060 ± 0.000 (0/2) | not flown | fit |")


def test_a_diffusion_run_is_scored_at_the_h1_it_flies(tmp_path):
    _chain(tmp_path, "regime_diffusion_s0_r0", _open_loop((1.0, 2.0), step1=(2.0, 4.0)), _closed_loop(0.05, 0))
    row = onpolicy_tables.table1(tmp_path, H_STD).splitlines()[2]
    assert row.startswith("| regime_diffusion_s0 | 0 | 2.000 | 2.000 | 2.000 | 2.000 |")


def test_the_full_table_ii_is_read_from_its_own_folders(tmp_path):
    _chain(tmp_path, "mlp_s0_r1", _open_loop((1.0, 2.0)), _closed_loop(0.02, 0))
    _write(tmp_path / "table2_off" / "mlp_s0_r1", _closed_loop(0.07, 1, trials=5))
    row = onpolicy_tables.by_model(tmp_path, H_STD, flown="table2").splitlines()[2]
    assert row.endswith("| not flown | p300_v0.5 0.070 ± 0.000 (1/5) | fit |")


def test_the_budget_rule_is_read_on_the_seeds_mean_curve(tmp_path):
    for seed, last in ((0, 0.97), (1, 0.95)):  # seed mean 1.0 at 2/3 of the budget, 0.96 at its end: 4% better
        name = f"mlp_s{seed}_r1"
        _chain(tmp_path, name, _open_loop((1.0, 2.0)), _closed_loop(0.02, 0))
        (tmp_path / "train" / name / "csv").mkdir()
        (tmp_path / "train" / name / "csv" / "metrics.csv").write_text(
            f"step,val/rmse_norm\n99,1.2\n199,1.0\n299,{last}\n")
    assert onpolicy_tables.by_model(tmp_path, H_STD).splitlines()[2].endswith("| no (+4.0%) |")
