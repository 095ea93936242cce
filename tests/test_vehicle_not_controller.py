"""The readers of the control-affine results: experiments/vehicle_not_controller_tables.py and affine_label_slope.py."""

import json

import numpy as np

from experiments import affine_label_slope, vehicle_not_controller_tables as tables


def _write(folder, metrics):
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps(metrics))


def test_tables_average_seeds_count_failures_and_refused_solves(tmp_path):
    for s, v in ((0, 0.1), (1, 0.3)):
        _write(tmp_path / "open_loop" / f"mlp_affine_s{s}", {"open_loop/rmse_norm": v,
                                                            "open_loop_events_post/rmse_norm": 2 * v,
                                                            "open_loop_shift/rmse_norm": 3 * v})
    _write(tmp_path / "closed_loop_on" / "mlp_affine_s0",
           {"closed_loop/p300_v0.5/rmse_mean": 0.05, "closed_loop/failures": 1, "closed_loop/trials": 2,
            "closed_loop/affine_steps": 40, "closed_loop/affine_fallbacks": 3})
    _write(tmp_path / "closed_loop_on" / "mlp_affine_s1",
           {"closed_loop/p300_v0.5/rmse_mean": None, "closed_loop/failures": 2, "closed_loop/trials": 2,
            "closed_loop/affine_steps": 10, "closed_loop/affine_fallbacks": 10})
    _write(tmp_path / "closed_loop_off" / "mlp_s0",
           {"closed_loop/p300_v0.5/rmse_mean": 0.07, "closed_loop/failures": 0, "closed_loop/trials": 2})
    t1 = tables.table1(tmp_path)
    assert "| mlp_affine | 2 | 0.200 ± 0.100 | 0.400 ± 0.200 | 0.600 ± 0.300 |" in t1 and "| mlp |" not in t1
    t2 = tables.table2(tmp_path)
    assert "| mlp_affine | solved | on | 2 | 0.050 ± 0.000 | 3/4 | 13/50 |" in t2  # the failed seed has no mean
    assert "| mlp | plain | off | 1 | 0.070 ± 0.000 | 0/2 | n/a |" in t2


def test_the_label_slope_fit_reads_back_a_known_slope():
    rng = np.random.default_rng(0)
    x, tau = rng.normal(size=(500, 5)), rng.normal(size=(500, 3))
    C = rng.normal(size=(3, 3))
    H = x @ rng.normal(size=(5, 3)) + tau @ C.T + 1.0
    np.testing.assert_allclose(affine_label_slope.affine_slope(x, tau, H), C, atol=1e-9)
