"""The benchmark's scoring: fair point estimates, H^0/H^1 from one chain, the benchmark flights and their event
windows."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from aermani.data import benchmark_flights
from aermani.data import config as dcfg
from aermani.eval.open_loop import run_open_loop
from aermani.vehicle import arm_vehicle
from reference64 import error_ratio, float32_bound, reverse_process

ARM = arm_vehicle()

pytestmark = pytest.mark.usefixtures("one_thread")


# -- point estimate -------------------------------------------------------------------------
class NoisySampler:
    """Draws truth + N(0, 1): one draw scores RMSE ~1, the mean of n ~1/sqrt(n). predict_batch is one draw, so a
    scorer that used it (single-sample scoring) would report ~1."""

    probabilistic = True

    def __init__(self, y):
        self.y, self.rng = y, np.random.default_rng(0)

    def predict_batch(self, frames):
        return self.sample_batch(frames, 1)[0]

    def sample_batch(self, frames, n):
        return self.y[None, : len(frames)] + self.rng.normal(size=(n, len(frames), 8))


def test_point_estimate_is_the_mean_of_point_samples_draws():
    rng = np.random.default_rng(1)
    y = rng.normal(size=(4000, 8))
    frames = np.zeros((4000, 11, 24))
    m = run_open_loop(NoisySampler(y), frames, y, np.ones(8), n_samples=8, point_samples=16, batch_size=4000)
    assert m["open_loop/rmse_norm"] == pytest.approx(0.25, rel=0.05)  # 1 / sqrt(16)
    assert m["open_loop/rmse_norm_1sample"] == pytest.approx(1.0, rel=0.05)
    assert m["open_loop/point_samples"] == 16
    m4 = run_open_loop(NoisySampler(y), frames, y, np.ones(8), n_samples=8, point_samples=4, batch_size=4000)
    assert m4["open_loop/rmse_norm"] == pytest.approx(0.5, rel=0.05)


def test_subsets_rescore_the_same_predictions_and_steps_get_their_prefix():
    y = np.random.default_rng(2).normal(size=(100, 8))
    mask = np.arange(100) < 30

    class TwoSteps:
        probabilistic = True

        def predict_batch(self, frames):
            raise AssertionError("a probabilistic predictor is scored on its draws")

        def sample_steps(self, frames, n):
            err = np.where(np.arange(len(frames))[None, :, None] < 30, 2.0, 0.0)  # only the subset is wrong
            return {0: np.repeat(y[None] + err, n, 0), 1: np.repeat(y[None], n, 0)}

        sample_batch = None

    m = run_open_loop(TwoSteps(), np.zeros((100, 11, 24)), y, np.ones(8), n_samples=2, point_samples=2,
                      subsets={"sub": mask})
    assert m["open_loop/rmse_norm"] == pytest.approx(2.0 * np.sqrt(0.3))
    assert m["sub/rmse_norm"] == pytest.approx(2.0) and m["sub/n_windows"] == 30
    assert m["open_loop_step1/rmse_norm"] == 0.0 and m["sub_step1/rmse_norm"] == 0.0
    with pytest.raises(ValueError, match="point_samples must be >= 1"):
        run_open_loop(TwoSteps(), np.zeros((100, 11, 24)), y, np.ones(8), point_samples=0)


def test_diffusion_h0_and_h1_come_from_one_chain(tmp_path):
    from aermani.conventions import DATA_SCHEMA
    from aermani.data.normalization import Normalizer
    from aermani.models.base import WindowSpec, build_model
    from aermani.runtime.artifact import save_artifact
    from aermani.runtime.batch import BatchPredictor

    spec = WindowSpec(**ARM.window_dims())
    torch.manual_seed(0)
    model = build_model("diffusion", spec, down_dims=[16, 32], num_train_timesteps=5).eval()
    rng = np.random.default_rng(0)
    norm = Normalizer(rng.normal(size=ARM.frame_dim), rng.uniform(0.5, 2, ARM.frame_dim), rng.normal(size=ARM.h_dim),
                      rng.uniform(0.5, 2, ARM.h_dim))
    path = save_artifact(tmp_path / "d", model, norm, spec, {"schema": DATA_SCHEMA, "trained_steps": 1})
    bp = BatchPredictor(path, seed=3, chunk=7)
    frames = rng.normal(size=(10, spec.history + 1, ARM.frame_dim))
    steps = bp.sample_steps(frames, 3)
    assert bp.steps == (0, 1) and steps[0].shape == steps[1].shape == (3, 10, 8)
    # H^0 = the full chain and H^1 the chain one step short, same noise: each within the float32 bound of the
    # reference loop in float64 on the same chunks of 7 windows and generator (tests/reference64.py)
    for k, got in ((0, steps[0]), (0, bp.sample_batch(frames, 3)), (1, steps[1])):
        refs = {}
        for dtype in (torch.float64, torch.float32):
            g = torch.Generator().manual_seed(3)  # the last step adds no noise: H^0 and H^1 draw the same
            h = torch.cat([reverse_process(bp.model, x, 3, g, dtype, k) for x in bp._chunks(frames, 3)], dim=1)
            refs[dtype] = norm.denormalize_h(h[:, :, 0].double())
        bound = float32_bound(refs[torch.float64], refs[torch.float32], steps=5 - k)
        assert error_ratio(torch.from_numpy(got), refs[torch.float64], bound) <= 1.0, k
    assert not np.allclose(steps[0], steps[1])


# -- benchmark flights ----------------------------------------------------------------------
def _arrays(mass_by_sample, flight=None, hz=100.0):
    n = len(mass_by_sample)
    return {"t": np.arange(n) / hz, "payload_mass": np.asarray(mass_by_sample, float),
            "flight": np.zeros(n, np.int64) if flight is None else np.asarray(flight)}


def test_event_windows_are_the_two_seconds_after_each_grasp_and_release():
    mass = np.zeros(1000)
    mass[100:400] = 0.1  # grasp at sample 100 (1.00 s), release at 400
    mass[700:] = 0.3  # grasp at 700
    a = _arrays(mass)
    assert benchmark_flights.event_indices(a).tolist() == [100, 400, 700]
    ends = np.arange(11, 992)
    got = ends[benchmark_flights.event_window_mask(a, ends, 2.0)]
    want = np.r_[100:300, 400:600, 700:900]
    assert got.tolist() == want.tolist()
    assert not benchmark_flights.event_window_mask(_arrays(np.zeros(50)), np.arange(50), 2.0).any()
    # a change of mass between two flights is not an event
    two = _arrays(np.r_[np.zeros(50), np.full(50, 0.1)], flight=np.r_[np.zeros(50), np.ones(50)].astype(np.int64))
    assert benchmark_flights.event_indices(two).size == 0
    with pytest.raises(ValueError, match="event window must be > 0"):
        benchmark_flights.event_window_mask(a, ends, 0.0)


def _sim_cfg(**over):
    from aermani.data.generate import build_cfg

    return build_cfg([f"data.{k}={v}" for k, v in over.items()])


def test_benchmark_flights_keep_the_training_key_and_have_their_own():
    base = _sim_cfg()
    key = dcfg.cache_key(dcfg.resolve(base))
    changed = _sim_cfg(**{"validation.benchmark.events.duration_s": 30})
    assert dcfg.cache_key(dcfg.resolve(changed)) == key  # the training set does not depend on them
    without = {k: v for k, v in base.items()}
    without["validation"] = {k: v for k, v in base["validation"].items() if k != "benchmark"}
    assert dcfg.cache_key(dcfg.resolve(without)) == key
    b0, b1 = dcfg.cache_key(benchmark_flights.resolve(base)), dcfg.cache_key(benchmark_flights.resolve(changed))
    assert len({key, b0, b1}) == 3


def test_benchmark_jobs_unseen_masses_in_turn_and_an_asmc_shift_flight():
    c = benchmark_flights.resolve(_sim_cfg())
    ev, sh = benchmark_flights.jobs(c)
    masses = {e[2] for e in ev["events"]}
    assert masses == {0.1, 0.3} and not masses & {m / 1000 for m in c["payloads_g"]}
    assert [e[1] for e in ev["events"][:4]] == ["attach", "release", "attach", "release"]
    assert ev["events"][0][2] == ev["events"][1][2] != ev["events"][2][2]
    assert ev["traj_kind"] == "random" and ev.get("controller", "pid") == "pid"
    assert sh["controller"] == "asmc" and sh["traj_kind"] == "lemniscate" and sh["payload_kg"] == 0.1
    with pytest.raises(ValueError, match="shift.prior='pid'"):
        benchmark_flights.resolve(_sim_cfg(**{"validation.benchmark.shift.prior": "pid"}))
    with pytest.raises(ValueError, match="payloads_g must list masses > 0 g"):
        benchmark_flights.resolve(_sim_cfg(**{"validation.benchmark.events.payloads_g": "[0]"}))


def test_short_benchmark_flights_fly_their_events_and_the_asmc(tmp_path):
    over = {"validation.benchmark.events.duration_s": 6, "validation.benchmark.events.first_s": "[1.0, 1.0]",
            "validation.benchmark.events.hold_s": "[2.0, 2.0]", "validation.benchmark.shift.duration_s": 4,
            "segment_s": 2, "root": str(tmp_path), "processes": 1}
    flights = benchmark_flights.load_or_generate(_sim_cfg(**over))
    ev = flights["events"]
    idx = benchmark_flights.event_indices(ev)
    assert np.allclose(ev["t"][idx], [1.0, 3.0, 5.0])
    assert ev["payload_mass"][idx].tolist() == [0.1, 0.0, 0.3]
    sh = flights["shift"]
    assert np.all(sh["payload_mass"] == 0.1) and np.abs(sh["chi_true"][:, 2] - sh["chi_d"][:, 2]).max() < 0.3
    meta = json.loads((flights["path"] / "meta.json").read_text())
    assert [f["controller"] for f in meta["flights"]] == ["pid", "asmc"]
    again = benchmark_flights.load_or_generate(_sim_cfg(**over))  # cached: the same arrays, not flown again
    assert again["path"] == flights["path"] and np.array_equal(again["events"]["H"], ev["H"])
    # The oracle rows' windows carry the true regime in every frame, as their training windows do.
    plain = benchmark_flights.windows(_sim_cfg(**over), 10, 8, 2.0)
    oracle = benchmark_flights.windows(_sim_cfg(**over), 10, 8, 2.0, extra=("payload_mass", "attached"))
    for name in ("events", "shift"):
        f0, f1 = plain[name][0], oracle[name][0]
        assert f1.shape == (*f0.shape[:2], f0.shape[2] + 2) and np.array_equal(f1[..., :-2], f0)
        assert np.array_equal(oracle[name][1], plain[name][1])
    frames = oracle["events"][0]
    assert set(np.unique(frames[..., -2])) <= {0.0, 0.1, 0.3} and set(np.unique(frames[..., -1])) == {0.0, 1.0}
    # With the logged commands of the same windows (a control-affine model is scored at them): inside a segment
    # step 0's command tau_t is the next window's last frame's tau_{t-1}.
    assert "tau" not in plain
    both = benchmark_flights.windows(_sim_cfg(**over), 10, 8, 2.0, commands=True)
    d = plain["shift"][1].shape[-1]
    for name in ("events", "shift"):
        tau, f = both["tau"][name], plain[name][0]
        assert tau.shape == (len(f), 8, d) and np.array_equal(both[name][0], f)
        next_frame = np.all(tau[:-1, 0] == f[1:, -1, 2 * d:3 * d], axis=1)  # but where a segment ends
        assert next_frame.mean() > 0.95


def test_table1_rows_give_diffusion_an_h1_row_and_mark_missing_scores():
    from aermani.eval.open_loop import table1_headers, table1_rows

    y = np.random.default_rng(3).normal(size=(50, 8))
    m = run_open_loop(NoisySampler(y), np.zeros((50, 11, 24)), y, np.ones(8), n_samples=4, point_samples=4)
    m.update({f"open_loop_step1/{k.split('/', 1)[1]}": v for k, v in m.items() if k.startswith("open_loop/")})
    rows = table1_rows(m, "diffusion")
    assert [r[0] for r in rows] == ["diffusion H^0", "diffusion H^1 (closed loop)"]
    assert all(len(r) == len(table1_headers(8)) for r in rows)
    col = table1_headers(8).index
    assert rows[0][col("mean")] == f"{m['open_loop/rmse_norm']:.3f}"
    assert rows[0][col("1 sample")] == f"{m['open_loop/rmse_norm_1sample']:.3f}"
    assert rows[0][col("events")] == rows[0][col("ctrl shift")] == "n/a"  # no benchmark flights scored
    assert [r[0] for r in table1_rows({"open_loop/rmse_norm": 0.5}, "mlp")] == ["mlp"]


@pytest.mark.slow
def test_linear_window_model_trains_and_scores_through_the_cli(tmp_path):
    from conftest import TINY_DATA, cli

    run = tmp_path / "linear_window"
    cli("train.py", "model=linear", "model.config.inputs=window", *TINY_DATA, f"hydra.run.dir={run}", root=tmp_path)
    out = tmp_path / "open"
    cli("evaluate.py", "eval=open_loop", f"ckpt_path={run / 'predictor'}", *TINY_DATA, "logger=none",
        f"hydra.run.dir={out}", root=tmp_path)
    m = json.loads((out / "metrics.json").read_text())
    assert m["open_loop/rmse_norm"] == m["open_loop/rmse_norm_1sample"] > 0  # deterministic: one draw = the point
    for prefix in ("open_loop_events", "open_loop_events_post", "open_loop_shift"):
        assert m[f"{prefix}/rmse_norm"] > 0 and m[f"{prefix}/n_windows"] > 0
    assert m["open_loop_events_post/n_windows"] < m["open_loop_events/n_windows"]
    assert "open_loop_step1/rmse_norm" not in m and "| linear |" in (out / "table.md").read_text()


# -- tables over training seeds ---------------------------------------------------------------
def _experiment(name: str):
    import importlib

    return importlib.import_module(f"experiments.{name}")


def _tables_module():
    return _experiment("tables")


def test_tables_merge_training_seeds_into_mean_std_and_summed_failures(tmp_path):
    tables = _tables_module()
    for seed, (rmse, fails) in enumerate([(0.05, 0), (0.07, 1), (0.09, 0)]):
        run = tmp_path / f"mlp_s{seed}"
        run.mkdir()
        run.joinpath("metrics.json").write_text(json.dumps({
            "closed_loop/p300_v0.5/rmse_mean": rmse, "closed_loop/p300_v0.5/rmse_std": 0.01,
            "closed_loop/p300_v0.5/failures": fails, "closed_loop/failures": fails, "closed_loop/trials": 5}))
    (tmp_path / "none").mkdir()
    (tmp_path / "none" / "metrics.json").write_text(json.dumps({"closed_loop/p300_v0.5/rmse_mean": 0.2}))
    runs = tables.by_method(tmp_path)
    assert list(runs) == ["none", "mlp"]  # seed folders grouped under one method, ORDER kept
    m = runs["mlp"]
    assert m["@seeds"] == 3 and runs["none"]["@seeds"] == 1
    assert m["closed_loop/p300_v0.5/rmse_mean"] == pytest.approx(0.07)
    assert m["closed_loop/p300_v0.5/rmse_mean@std"] == pytest.approx(0.02)  # sample std over seeds
    assert m["closed_loop/failures"] == 1 and m["closed_loop/trials"] == 15
    row = [r for r in tables.table2(tmp_path).splitlines() if r.startswith("| DNN")][0]
    assert "0.070 ± 0.020 [0.010] (1 failed)" in row and "1/15" in row


def test_summary_states_each_methods_training_steps(tmp_path):
    tables = _tables_module()
    for name, steps in (("mlp_s0", 3000), ("gpt2_s0", 6000), ("gpt2_s1", 12000), ("sysid_s0", 0)):
        for kind, metrics in (("train", {"train/steps": steps}), ("open", {"open_loop/rmse_norm": 0.2}),
                              ("closed", {"closed_loop/p300_v0.5/rmse_mean": 0.05})):
            (tmp_path / kind / name).mkdir(parents=True)
            (tmp_path / kind / name / "metrics.json").write_text(json.dumps(metrics))
    text = tables.summary(tmp_path / "open", tmp_path / "closed", tmp_path / "train")
    rows = {r.split(" | ")[0][2:]: r.split(" | ")[2] for r in text.splitlines()[2:]}
    assert rows == {"SysID": "fit", "DNN": "3000", "GPT-2": "6000-12000"}
    assert " | steps | " in text.splitlines()[0]
    assert " steps " not in tables.summary(tmp_path / "open", tmp_path / "closed").splitlines()[0]


def test_lr_choice_takes_the_lowest_final_score_ties_to_the_smaller_rate(tmp_path, capsys):
    lr_choice = _experiment("lr_choice")
    for name, score in (("mlp_lr0.001", 0.30), ("mlp_lr0.003", 0.25), ("mlp_lr0.01", 0.25),
                        ("gp_lr0.01", 0.20), ("gp_lr0.1", 0.40)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.json").write_text(json.dumps({"val/rmse_norm": score}))
    (tmp_path / "gpt2_lr0.0003").mkdir()  # unfinished: no metrics.json, not a candidate
    assert lr_choice.main([str(tmp_path), "--table", str(tmp_path / "lr.md")]) == 0
    assert sorted(capsys.readouterr().out.split("\n")) == ["", "gp 0.01", "mlp 0.003"]
    assert "| mlp | 0.003 | 0.2500 | yes |" in (tmp_path / "lr.md").read_text()
    assert lr_choice.main([str(tmp_path / "missing")]) == 2


def test_learning_curves_flattening_and_wall_time_per_seed(tmp_path):
    curves = _experiment("learning_curves")
    steps = np.array([1000, 2000, 3000])
    assert curves.flattening(steps, np.array([1.0, 0.5, 0.49])) == pytest.approx(0.02)
    for seed, wall in ((0, 100.0), (1, 300.0)):
        run = tmp_path / f"mlp_s{seed}"
        (run / "csv").mkdir(parents=True)
        (run / "csv" / "metrics.csv").write_text("step,val/rmse_norm\n999,0.5\n1999,0.4\n")
        (run / "metrics.json").write_text(json.dumps({"train/wall_s": wall}))
    runs, walls = curves.curves_by_model(tmp_path)["mlp"]
    assert walls == [100.0, 300.0] and runs[0] == [(999, 0.5), (1999, 0.4)]


def test_budget_rule_doubles_only_unflattened_models_that_reached_their_budget(tmp_path):
    curves = _experiment("learning_curves")
    train, budgets = tmp_path / "train", tmp_path / "budgets.txt"
    for name, values in (("mlp", (0.30, 0.25, 0.249)), ("gpt2", (0.30, 0.25, 0.20))):
        for seed in (0, 1):
            run = train / f"{name}_s{seed}"
            (run / "csv").mkdir(parents=True)
            rows = "".join(f"{s},{v}\n" for s, v in zip((1000, 2000, 3000), values))
            (run / "csv" / "metrics.csv").write_text("step,val/rmse_norm\n" + rows)
            (run / "metrics.json").write_text(json.dumps({"train/wall_s": 1.0}))
    assert curves.raise_budgets(train, budgets, 3000, 50000) == [
        "gpt2: 20.0% over the last third at 3000 steps -> 6000 steps"]
    assert budgets.read_text() == "gpt2 6000\n"
    # Its runs have not reached 6000 steps yet: nothing more to raise, and the rule says so by exit status.
    assert curves.raise_budgets(train, budgets, 3000, 50000) == []
    with pytest.raises(SystemExit) as done:
        curves.main([str(train), "--raise-budgets", str(budgets), "--steps", "3000"])
    assert done.value.code == 1
    budgets.unlink()
    assert curves.raise_budgets(train, budgets, 3000, 4000)[0].endswith("-> 4000 steps")  # capped at the paper's
    assert curves.raise_budgets(train, tmp_path / "b2.txt", 3000, 3000) == []  # already at the cap
