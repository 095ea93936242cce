"""The NanoBench source on the excerpt shipped in tests/data/nanobench (BSD-3, its licence beside it): reading and
refusals, the nominal actuation model, the rows kept, strict causality of every model input, and the splits."""

from __future__ import annotations

import gzip
import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest

from aermani.data import nanobench as nb
from aermani.data.config import SOURCES
from aermani.data import nanobench_splits as sp
from conftest import ROOT

EXCERPT = ROOT / "tests" / "data" / "nanobench"
CIRCLE = EXCERPT / "B2_circle_slow_rep3.csv.gz"
TREFOIL = EXCERPT / "mellinger_trefoil" / "B9_trefoil_slow_rep2.csv.gz"
GROUNDED = EXCERPT / "B7_oval_slow_rep1.csv.gz"
CFG = {"log_hz": 100, "derivative": {"method": "savgol", "window": 21, "order": 3}}


def _flight(path: Path) -> tuple[dict, dict]:
    v = nb.crazyflie()
    return nb.flight_arrays(Path(path), CFG, v.actuation, v.mbar_array)


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with gzip.open(path, "rt") as f:
        lines = f.read().splitlines()
    return lines[0].split(","), [r.split(",") for r in lines[1:]]


def _write(path: Path, header: list[str], rows: list[list[str]]) -> Path:
    with gzip.open(path, "wt") as f:
        f.write("\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n")
    return path


def _frames(a: dict) -> np.ndarray:
    """What a model sees at each kept row t: (chi_t, chi_dot_t, tau_{t-1}) (windows.frame_array's layout); NaN where
    t is the first row of its segment (no tau_{t-1} in it)."""
    tau_prev = np.full_like(a["tau"], np.nan)
    same = a["segment"][1:] == a["segment"][:-1]
    tau_prev[1:][same] = a["tau"][:-1][same]
    return np.concatenate([a["chi"], a["chi_dot"], tau_prev], 1)


# ------------------------------------------------------------------------------------------------ reading --
def test_excerpt_flights_load_with_their_names_and_controllers():
    a, info = _flight(CIRCLE)
    assert info["key"] == "pid/B2_circle_slow_rep3" and info["family"] == "circle" and info["speed"] == "slow"
    assert info["metadata"]["trajectory_type"] == "circle"
    n = len(a["t"])
    assert n > 400 and a["chi"].shape == (n, 6) and a["chi_dot"].shape == (n, 6) and a["tau"].shape == (n, 6)
    assert a["H"].shape == (n, 6) and np.isfinite(a["chi_dot"]).all()
    assert (np.diff(a["segment"]) >= 0).all()
    assert (a["chi"][:, 2] > nb.AIRBORNE_Z_M).all()  # only airborne rows
    assert 2.5 < a["vbat"].min() <= a["vbat"].max() < 4.3
    b, tinfo = _flight(TREFOIL)
    assert tinfo["key"] == "mellinger/B9_trefoil_slow_rep2" and tinfo["family"] == "trefoil"
    assert "metadata" not in tinfo  # the trefoils come without one


def test_names_of_the_release_layout(tmp_path):
    (tmp_path / "B2_circle_slow_rep03").mkdir()
    assert nb.flight_name(tmp_path / "B2_circle_slow_rep03" / "aligned.csv") == "B2_circle_slow_rep3"
    assert nb.flight_name(Path("x/B9_trefoil_fast_rep12.csv.gz")) == "B9_trefoil_fast_rep12"
    assert nb.family_of("B6_linear_ramp_rep2") == "linear_ramp" and nb.speed_of("B6_linear_ramp_rep2") is None


def test_plain_csv_reads_like_gzip(tmp_path):
    plain = tmp_path / "B2_circle_slow_rep3.csv"
    with gzip.open(CIRCLE, "rt") as f:
        plain.write_text(f.read())
    a, _ = _flight(CIRCLE)
    b, _ = _flight(plain)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_a_log_that_never_flies_is_skipped_with_one_warning(caplog):
    assert _flight(GROUNDED)[0] is None
    nb._LAST_READ.clear()
    with caplog.at_level(logging.WARNING, logger="aermani.data.nanobench"):
        flights = nb.read_flights(EXCERPT, CFG)
        assert nb.read_flights(EXCERPT, CFG) is flights  # read once per run: the check before work, then the load
    assert sorted(flights) == ["mellinger/B9_trefoil_slow_rep2", "pid/B2_circle_slow_rep3"]
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warned) == 1 and "B7_oval_slow_rep1" in warned[0] and "never fly" in warned[0]


def test_a_changed_log_is_read_again(tmp_path):
    root = tmp_path / "logs"
    root.mkdir()
    shutil.copy(CIRCLE, root / CIRCLE.name)
    first = nb.read_flights(root, CFG)
    header, rows = _rows(CIRCLE)
    for r in rows[200:]:
        r[header.index("pz")] = repr(float(r[header.index("pz")]) + 0.01)
    _write(root / CIRCLE.name, header, rows)
    again = nb.read_flights(root, CFG)
    assert again is not first
    assert not np.array_equal(again["pid/B2_circle_slow_rep3"][0]["chi"], first["pid/B2_circle_slow_rep3"][0]["chi"])


def _same_flights(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for k in a:
        assert a[k][1] == b[k][1] and sorted(a[k][0]) == sorted(b[k][0])
        for field in a[k][0]:
            assert a[k][0][field].dtype == b[k][0][field].dtype
            np.testing.assert_array_equal(a[k][0][field], b[k][0][field])


def test_a_later_process_reads_the_parsed_logs_from_the_cache(tmp_path, monkeypatch, caplog):
    nb._LAST_READ.clear()
    fresh = nb.read_flights(EXCERPT, CFG)
    nb._LAST_READ.clear()
    checked = nb.read_flights(EXCERPT, CFG, tmp_path, write_cache=False)  # the check before work: writes nothing
    assert not tmp_path.joinpath("parsed-logs").exists()
    first = nb.read_flights(EXCERPT, CFG, tmp_path)  # the load after it: writes the entry, parses nothing again
    assert first is checked
    (entry,) = (tmp_path / "parsed-logs").iterdir()
    assert sorted(f.name for f in entry.iterdir()) == ["arrays.npz", "index.json"]
    nb._LAST_READ.clear()  # a new process: nothing in memory
    monkeypatch.setattr(nb, "flight_arrays", lambda *a, **k: pytest.fail("parsed again despite the cache"))
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="aermani.data.nanobench"):
        cached = nb.read_flights(EXCERPT, CFG, tmp_path)
    _same_flights(cached, fresh)
    _same_flights(first, fresh)
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warned) == 1 and "B7_oval_slow_rep1" in warned[0]  # the skipped log is still named


def test_the_cache_misses_on_a_changed_log_or_setting_and_survives_a_broken_entry(tmp_path, caplog):
    root, cache = tmp_path / "logs", tmp_path / "cache"
    root.mkdir()
    shutil.copy(CIRCLE, root / CIRCLE.name)
    nb._LAST_READ.clear()
    first = nb.read_flights(root, CFG, cache)
    header, rows = _rows(CIRCLE)
    for r in rows[200:]:
        r[header.index("pz")] = repr(float(r[header.index("pz")]) + 0.01)
    _write(root / CIRCLE.name, header, rows)
    nb._LAST_READ.clear()
    changed = nb.read_flights(root, CFG, cache)
    key = "pid/B2_circle_slow_rep3"
    assert not np.array_equal(changed[key][0]["chi"], first[key][0]["chi"])
    nb._LAST_READ.clear()
    other = nb.read_flights(root, {**CFG, "derivative": {"method": "savgol", "window": 11, "order": 3}}, cache)
    assert not np.array_equal(other[key][0]["H"], changed[key][0]["H"])
    assert len(list((cache / "parsed-logs").iterdir())) == 3
    for entry in (cache / "parsed-logs").iterdir():
        (entry / "arrays.npz").write_bytes(b"not a zip")
    nb._LAST_READ.clear()
    with caplog.at_level(logging.WARNING, logger="aermani.data.parsed_logs"):
        again = nb.read_flights(root, CFG, cache)
    _same_flights(again, changed)
    assert any("does not read back" in r.getMessage() for r in caplog.records)
    nb._LAST_READ.clear()
    _same_flights(nb.read_flights(root, CFG, cache), changed)  # rewritten whole


# ----------------------------------------------------------------------------------------------- refusals --
@pytest.mark.parametrize("column", ["motor_motor_m3", "qw", "pwr_pm_vbat", "pid_controller_cmd_thrust"])
def test_missing_column_is_refused_naming_file_column_and_sources(tmp_path, column):
    header, rows = _rows(CIRCLE)
    i = header.index(column)
    bad = _write(tmp_path / "B2_circle_slow_rep3.csv.gz", header[:i] + header[i + 1:],
                 [r[:i] + r[i + 1:] for r in rows])
    with pytest.raises(nb.NanoBenchLogError) as e:
        _flight(bad)
    msg = str(e.value)
    assert str(bad) in msg and repr(column) in msg and f"data sources: {', '.join(SOURCES)}" in msg and "\n" not in msg


def test_malformed_value_is_refused_naming_column_and_row(tmp_path):
    header, rows = _rows(CIRCLE)
    rows[41][header.index("pz")] = "1.0.3"
    bad = _write(tmp_path / "f.csv.gz", header, rows)
    with pytest.raises(nb.NanoBenchLogError, match=r"f\.csv\.gz: column 'pz' is malformed at data row 42"):
        _flight(bad)


def test_a_log_of_another_schema_is_refused(tmp_path):
    other = tmp_path / "flight.csv"  # the project's own CSV schema (data=csv)
    other.write_text("t,x,y,z,roll,pitch,yaw\n0,0,0,1,0,0,0\n")
    with pytest.raises(nb.NanoBenchLogError, match=r"flight\.csv: column 'px' missing .*data sources: sim, csv"):
        _flight(other)


def test_non_increasing_time_and_wrong_rate_are_refused(tmp_path):
    header, rows = _rows(CIRCLE)
    ti = header.index("t")
    rows[10][ti] = rows[9][ti]
    with pytest.raises(nb.NanoBenchLogError, match="column 't' must increase, but data row 11"):
        _flight(_write(tmp_path / "a.csv.gz", header, rows))
    with pytest.raises(nb.NanoBenchLogError, match="not the 1/log_hz"):
        v = nb.crazyflie()
        nb.flight_arrays(CIRCLE, {**CFG, "log_hz": 200}, v.actuation, v.mbar_array)


def test_missing_folder_and_empty_folder_are_refused(tmp_path):
    with pytest.raises(nb.NanoBenchLogError, match="no such file or folder"):
        nb.log_files(tmp_path / "nope")
    with pytest.raises(nb.NanoBenchLogError, match="no \\*.csv or \\*.csv.gz files"):
        nb.log_files(tmp_path)


# ------------------------------------------------------------------------------------------------ physics --
def test_equal_motors_level_give_pure_vertical_force():
    act = nb.crazyflie().actuation
    pwm = np.full((1, 4), 40000.0)
    tau = nb.nominal_tau(pwm, np.zeros((1, 3)), act)
    f = nb.motor_thrusts(pwm, act)[0, 0]
    assert f == pytest.approx(sum(c * 40000.0 ** k for k, c in enumerate(act["pwm_to_thrust"])))
    np.testing.assert_allclose(tau[0], [0, 0, 4 * f, 0, 0, 0], atol=1e-15)
    assert nb.motor_thrusts(np.zeros((1, 4)), act).sum() == 0  # a stopped motor pushes nothing


def test_motor_geometry_signs():
    """Left motors (M3, M4) up: +roll; back motors (M2, M3) up: nose up (+pitch about y-left); M2, M4 up: +yaw."""
    act = nb.crazyflie().actuation
    base = np.full(4, 40000.0)
    for motors, axis in (((2, 3), 3), ((1, 2), 4), ((1, 3), 5)):
        pwm = base.copy()
        pwm[list(motors)] += 2000
        tau = nb.nominal_tau(pwm[None], np.zeros((1, 3)), act)[0]
        assert tau[axis] > 0 and np.abs(np.delete(tau[3:], axis - 3)).max() < 1e-12 * abs(tau[axis]) + 1e-18


def test_tilted_thrust_points_along_body_z_and_torques_are_w_transpose_m():
    from aermani.conventions import euler_rate_matrix

    act = nb.crazyflie().actuation
    eta = np.array([[0.3, -0.2, 1.0]])
    pwm = np.array([[41000.0, 39000.0, 40500.0, 40000.0]])
    tau = nb.nominal_tau(pwm, eta, act)[0]
    thrust, m_body = nb.body_wrench(nb.motor_thrusts(pwm, act), act)
    R = nb.rotation_zyx(eta)[0]
    np.testing.assert_allclose(tau[:3], R @ [0, 0, thrust[0]], rtol=1e-12)
    np.testing.assert_allclose(tau[3:], euler_rate_matrix(0.3, -0.2).T @ m_body[0], rtol=1e-12)
    assert np.linalg.norm(tau[:3]) == pytest.approx(thrust[0])


def test_quaternion_euler_round_trip():
    rng = np.random.default_rng(0)
    eta = np.stack([rng.uniform(-1, 1, 50), rng.uniform(-1.2, 1.2, 50), rng.uniform(-3, 3, 50)], 1)
    R = nb.rotation_zyx(eta)
    w = np.sqrt(1 + R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2]) / 2
    q = np.stack([(R[:, 2, 1] - R[:, 1, 2]) / (4 * w), (R[:, 0, 2] - R[:, 2, 0]) / (4 * w),
                  (R[:, 1, 0] - R[:, 0, 1]) / (4 * w), w], 1)
    back = nb.euler_zyx(q)
    np.testing.assert_allclose(back[:, :2], eta[:, :2], atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (back[:, 2] - eta[:, 2]))), 0, atol=1e-12)


def test_causal_derivative_is_exact_on_a_quadratic_and_one_sided():
    t = np.arange(40) * 0.01
    x = (3.0 * t ** 2 - 2.0 * t + 1.0)[:, None]
    d = nb.causal_derivative(x, 0.01)
    assert np.isnan(d[: nb.CAUSAL_WINDOW - 1]).all()
    np.testing.assert_allclose(d[nb.CAUSAL_WINDOW - 1:, 0], 6.0 * t[nb.CAUSAL_WINDOW - 1:] - 2.0, atol=1e-9)
    y = x.copy()
    y[30:] += 5.0  # a change after row 29 leaves every estimate up to row 29 alone
    np.testing.assert_array_equal(nb.causal_derivative(y, 0.01)[:30], d[:30])


def test_labels_follow_eq4_with_the_vehicle_mbar():
    a, _ = _flight(CIRCLE)
    mbar = nb.crazyflie().mbar_array
    np.testing.assert_allclose(a["H"], a["tau"] - mbar * a["chi_ddot"], rtol=0, atol=1e-15)
    # Real-data sanity: the vehicle holds its height on average, so the mean vertical H is the nominal thrust minus
    # nothing but gravity's share of it: positive, and within the map's range (it over-states thrust at low voltage).
    m, g = mbar[0], 9.81
    assert abs(a["chi_ddot"][:, 2].mean()) < 0.5
    assert m * g < a["tau"][:, 2].mean() < 3 * m * g
    np.testing.assert_allclose(a["H"][:, 2].mean(), a["tau"][:, 2].mean() - m * a["chi_ddot"][:, 2].mean())


def test_stale_motor_rows_are_cut():
    pwm = np.cumsum(np.random.default_rng(1).normal(0, 50, (40, 4)), 0) + 40000
    pwm[10:20] = np.linspace(pwm[10], pwm[19], 10)  # a dropout the release interpolated across
    stale = nb.stale_command_rows(pwm)
    assert stale[10:20].all() and not stale[:9].any() and not stale[21:].any()


# ---------------------------------------------------------------------------------------------- causality --
@pytest.mark.parametrize("path", [CIRCLE, TREFOIL], ids=["pid_circle", "mellinger_trefoil"])
def test_model_inputs_at_t_use_no_raw_sample_after_t(tmp_path, path):
    """Perturb every value of every raw row after row r (all columns but t): the frame at each kept row <= r is
    unchanged, bit for bit. The label H at r does change (it may reach past t), so the perturbation is felt."""
    header, rows = _rows(path)
    a, _ = _flight(path)
    t0 = float(rows[0][0])
    row_of = {round(float(t), 6): i for i, t in enumerate(float(r[0]) - t0 for r in rows)}
    kept_rows = np.array([row_of[round(t, 6)] for t in a["t"]])
    rng = np.random.default_rng(0)
    ti = header.index("t")
    for r in kept_rows[[30, len(kept_rows) // 2, -40]]:
        bent = [list(x) for x in rows]
        for k in range(r + 1, len(rows)):
            for j in range(len(header)):
                if j != ti:
                    bent[k][j] = repr(float(rows[k][j]) * (1 + 0.3 * rng.standard_normal()) + rng.standard_normal())
        b, _ = _flight(_write(tmp_path / path.name, header, bent))
        b_rows = np.array([row_of[round(t, 6)] for t in b["t"]])
        common, ia, ib = np.intersect1d(kept_rows[kept_rows <= r], b_rows, return_indices=True)
        assert len(common) > 20 and common[-1] == r
        fa, fb = _frames(a)[ia], _frames(b)[ib]
        np.testing.assert_array_equal(fa, fb)
        assert not np.allclose(a["H"][ia[-1]], b["H"][ib[-1]])


# ------------------------------------------------------------------------------------------------- splits --
def _infos() -> list[dict]:
    """The flights the committed tables name, with what derive reads (Mellinger flights carry no voltage there)."""
    keys = sorted({k for s in sp.SPLITS.values() for part in s.values() for k in part})
    out = []
    for k in keys:
        ctrl, name = k.split("/")
        out.append({"key": k, "name": name, "controller": ctrl, "family": nb.family_of(name),
                    "speed": nb.speed_of(name), "vbat_mean": sp.VBAT_MEAN.get(k, np.nan)})
    return out


def test_committed_splits_follow_their_stated_rules():
    assert set(sp.SPLITS) == set(sp.NAMES)
    assert sp.derive(_infos()) == sp.SPLITS


def test_splits_are_by_flight_and_hold_out_validation_flights_from_training():
    for name, s in sp.SPLITS.items():
        train, val, test = set(s["train"]), set(s["validation"]), set(s["test"])
        assert not train & test, name
        assert val < train and 0.1 < len(val) / len(train) < 0.3, name
    fam = lambda k: nb.family_of(k.split("/")[1])  # noqa: E731
    path, speed, ctrl, bat = (sp.SPLITS[n] for n in sp.NAMES)
    assert {fam(k) for k in path["train"]} == set(sp.PATH_TRAIN_FAMILIES)
    assert {fam(k) for k in path["test"]} == {"trefoil"} and all(k.startswith("pid/") for k in path["test"])
    assert all(nb.speed_of(k.split("/")[1]) == "fast" for k in speed["test"])
    assert not any(nb.speed_of(k.split("/")[1]) == "fast" for k in speed["train"])
    assert all(k.startswith("pid/") for k in ctrl["train"]) and all(k.startswith("mellinger/") for k in ctrl["test"])
    assert len(ctrl["train"]) == len(sp.VBAT_MEAN)  # every PID flight
    assert max(sp.VBAT_MEAN[k] for k in bat["test"]) + 0.1 < min(sp.VBAT_MEAN[k] for k in bat["train"])


def test_unknown_split_is_refused():
    with pytest.raises(ValueError, match="data.split='random'; allowed: path, speed, controller, battery"):
        sp.check("random")


def test_excerpt_has_its_licence_beside_it():
    assert "BSD 3-Clause" in (EXCERPT / "LICENSE").read_text()
    assert "Syed Izzat Ullah and Jose Baca" in (EXCERPT / "README.md").read_text()
    shutil.disk_usage(EXCERPT)  # the folder exists in a fresh clone (no /work/shared read anywhere here)


def test_committed_tables_are_what_render_writes():
    text = (ROOT / "src" / "aermani" / "data" / "nanobench_splits.py").read_text()
    infos = [i for i in _infos() if i["controller"] == "mellinger" or i["key"] in sp.VBAT_MEAN]
    assert sp.render(sp.derive(infos), infos) in text


def test_frames_are_the_windows_layout():
    from aermani.data.windows import frame_array

    a, _ = _flight(CIRCLE)
    mine = _frames(a)
    ok = ~np.isnan(mine).any(1)
    assert ok.sum() > len(ok) - 5
    np.testing.assert_array_equal(mine[ok], frame_array(a)[ok])


# ------------------------------------------------------------------------------------------- the dataset --
def _release_like(tmp_path: Path) -> Path:
    """The excerpt plus a copy of its circle under the name of a validation flight of the controller split."""
    root = tmp_path / "release"
    shutil.copytree(EXCERPT, root)
    held = sp.SPLITS["controller"]["validation"][1]
    assert held == "pid/B2_circle_slow_rep2"
    shutil.copy(CIRCLE, root / "B2_circle_slow_rep2.csv.gz")
    return root


def test_dataset_holds_validation_flights_out_whole_and_scores_the_test_flights(tmp_path):
    from aermani.data.datamodule import FlightDataModule
    from aermani.data.sources import load

    root = _release_like(tmp_path)
    cfg = {"source": "nanobench", "path": str(root), "split": "controller", "vehicle": "crazyflie",
           "batch_size": 32}
    ds = load(cfg)
    names = {f["key"]: i for i, f in enumerate(ds.meta["flights"])}
    assert set(np.unique(ds.train["flight"])) == {names["pid/B2_circle_slow_rep2"], names["pid/B2_circle_slow_rep3"]}
    assert set(np.unique(ds.validation["flight"])) == {names["mellinger/B9_trefoil_slow_rep2"]}
    assert ds.meta["heldout_flights"] == ["pid/B2_circle_slow_rep2"] and ds.vehicle.name == "crazyflie"
    assert ds.train["chi"].shape[1] == 6 and "vbat" in ds.train
    dm = FlightDataModule(cfg, {"history": 10, "horizon": 8})
    dm.setup()
    held = names["pid/B2_circle_slow_rep2"]
    assert (ds.train["flight"][dm.val_ends] == held).all() and len(dm.val_ends) > 100
    assert not (ds.train["flight"][dm.train_ends] == held).any()
    frames, H = dm.validation_flight_windows()  # the open loop's windows: the test flight's
    assert frames.shape[1:] == (11, 18) and H.shape[1:] == (8, 6) and len(frames) > 300


def test_split_with_none_of_its_test_flights_is_refused():
    from aermani.data.sources import load

    with pytest.raises(nb.NanoBenchLogError, match="data.split='path': none of its test flights is under"):
        load({"source": "nanobench", "path": str(EXCERPT), "split": "path", "vehicle": "crazyflie"})


def test_a_vehicle_with_joints_is_refused():
    from aermani.data.sources import load

    with pytest.raises(ValueError, match="data=nanobench needs a quadrotor vehicle .* vehicle 'arm' has joints"):
        load({"source": "nanobench", "path": str(EXCERPT), "split": "controller", "vehicle": "arm"})


def test_train_and_evaluate_open_loop_through_the_cli(tmp_path):
    from conftest import cli

    data = ["data=nanobench", f"data.path={EXCERPT}", "data.split=controller", "data.batch_size=32"]
    run = tmp_path / "train"
    cli("train.py", "model=mlp", *data, "trainer.max_steps=12", "trainer.val_check_interval=6", "logger=csv",
        f"hydra.run.dir={run}", root=tmp_path)
    m = json.loads((run / "metrics.json").read_text())
    assert m["train/steps"] == 12 and "val/rmse_norm/H6" in m and "val/rmse_norm/H7" not in m
    assert len(list(tmp_path.rglob("parsed-logs/*/arrays.npz"))) == 1  # the run left the parsed logs for the next
    out = tmp_path / "eval"
    cli("evaluate.py", "eval=open_loop", f"ckpt_path={run / 'predictor'}", *data, "eval.n_samples=4",
        "eval.window_stride=3", "logger=csv", f"hydra.run.dir={out}", root=tmp_path)
    e = json.loads((out / "metrics.json").read_text())
    assert e["open_loop/rmse_norm"] > 0 and "open_loop/rmse_norm/H6" in e
    from aermani.data.datamodule import FlightDataModule

    dm = FlightDataModule({"source": "nanobench", "path": str(EXCERPT), "split": "controller",
                           "vehicle": "crazyflie"}, {"history": 10, "horizon": 8})
    n_all = len(dm.validation_flight_windows()[0])
    assert e["open_loop/n_windows"] == -(-n_all // 3)  # every third window of the test flight
    assert "| mlp |" in (out / "table.md").read_text()
    bad = cli("train.py", "model=mlp", "data=nanobench", f"data.path={EXCERPT}", "data.split=path", root=tmp_path,
              check=False)
    assert bad.returncode == 2 and "none of its test flights" in bad.stderr.strip().splitlines()[-1]


def test_the_sources_are_one_tuple():
    from aermani.data.sources import READERS

    assert set(READERS) | {"sim"} == set(SOURCES) and len(SOURCES) == len(set(SOURCES))


# ------------------------------------------------------------------------------------------ oracle inputs --
def test_oracle_inputs_widen_every_frame_by_the_true_regime(tmp_path):
    from aermani.data.datamodule import FlightDataModule
    from aermani.errors import UserError

    cfg = {"source": "nanobench", "path": str(_release_like(tmp_path)), "split": "controller",
           "vehicle": "crazyflie", "batch_size": 32}
    dm = FlightDataModule({**cfg, "oracle_inputs": ["vbat"]}, {"history": 10, "horizon": 8})
    dm.setup()
    assert (dm.spec.frame_dim, dm.spec.extra_dim) == (19, 1)
    frames, _ = dm.validation_flight_windows()
    v = dm.dataset.validation["vbat"]
    assert frames.shape[2] == 19 and set(np.round(frames[:, -1, -1], 9)) <= set(np.round(v, 9))
    plain = FlightDataModule(cfg, dm.spec)  # a spec of another width than the data's is refused
    with pytest.raises(UserError, match="0 oracle input.*extra_dim=1"):
        plain.setup()
    with pytest.raises(ValueError, match=r"data.oracle_inputs=\['voltage'\]: each at most once, from vbat"):
        FlightDataModule({**cfg, "oracle_inputs": ["voltage"]}, {"history": 10, "horizon": 8})


def test_an_oracle_model_cannot_fly(tmp_path):
    import torch

    from aermani.conventions import DATA_SCHEMA
    from aermani.data.normalization import Normalizer
    from aermani.errors import UserError
    from aermani.models.base import WindowSpec, build_model
    from aermani.runtime.artifact import save_artifact
    from aermani.runtime.online import OnlinePredictor

    spec = WindowSpec(history=2, horizon=1, frame_dim=19, h_dim=6, extra_dim=1)
    model = build_model("linear", spec)
    norm = Normalizer(torch.zeros(19), torch.ones(19), torch.zeros(6), torch.ones(6))
    meta = {"schema": DATA_SCHEMA, "trained_steps": 0, "vehicle": nb.crazyflie().as_dict()}
    path = save_artifact(tmp_path / "o", model, norm, spec, meta)
    with pytest.raises(UserError, match="1 oracle input.*not a predictor a vehicle can fly"):
        OnlinePredictor(path)


@pytest.mark.slow
def test_oracle_run_trains_and_scores_through_the_cli_and_needs_its_inputs_at_evaluation(tmp_path):
    from conftest import cli

    data = ["data=nanobench", f"data.path={EXCERPT}", "data.split=controller", "data.batch_size=32"]
    run = tmp_path / "train"
    cli("train.py", "model=mlp", *data, "data.oracle_inputs=[vbat]", "trainer.max_steps=6", "logger=csv",
        f"hydra.run.dir={run}", root=tmp_path)
    out = tmp_path / "eval"
    cli("evaluate.py", "eval=open_loop", f"ckpt_path={run / 'predictor'}", *data, "data.oracle_inputs=[vbat]",
        "eval.n_samples=2", "logger=csv", f"hydra.run.dir={out}", root=tmp_path)
    assert json.loads((out / "metrics.json").read_text())["open_loop/rmse_norm"] > 0
    bad = cli("evaluate.py", "eval=open_loop", f"ckpt_path={run / 'predictor'}", *data, "eval.n_samples=2",
              f"hydra.run.dir={tmp_path / 'bad'}", root=tmp_path, check=False)
    assert bad.returncode == 2 and "oracle input" in bad.stderr.strip().splitlines()[-1]
