"""Flight data: trajectories, labels, windows, on-disk format, CSV logs, DataModule."""

from __future__ import annotations

import json
import types

import numpy as np
import pytest
import torch

from aermani.control.trajectories import LemniscateTrajectory, RandomSinusoidTrajectory
from aermani.conventions import GRAVITY
from aermani.data import sim_source, sources, store
from aermani.data.datamodule import FlightDataModule
from aermani.data.labels import differentiate, residual_labels
from aermani.data.logs import load_csv_dataset, write_csv
from aermani.data.sim_source import load_or_generate
from aermani.data.store import DatasetError, load_dataset, write_dataset
from aermani.data.windows import frame_array, gather_windows, window_starts
from aermani.models.base import WindowSpec
from aermani.vehicle import arm_vehicle

ARM = arm_vehicle()

SPEC = WindowSpec(history=10, horizon=8, **ARM.window_dims())


def synthetic(c: dict):
    """Stand-in for the simulator: smooth random flights, segments of segment_s, seeded."""
    rng = np.random.default_rng(int(c["seed"]))
    out = []
    for f, grams in enumerate(c["payloads_g"]):
        n = int(c["flight_s"] * c["log_hz"])
        t = np.arange(n) / c["log_hz"]
        w = rng.uniform(0.2, 2.0, 8)
        chi = np.sin(w * t[:, None] + rng.uniform(0, 6, 8)) + 0.01 * rng.standard_normal((n, 8))
        chi_dot = w * np.cos(w * t[:, None]) + 0.01 * rng.standard_normal((n, 8))
        tau = rng.standard_normal((n, 8)) + np.array([0, 0, 30, 0, 0, 0, 0, 0.0]) + grams / 100
        seg_len = int(c["segment_s"] * c["log_hz"])
        seg = np.minimum(np.arange(n) // seg_len, n // seg_len - 1) + f * (n // seg_len)
        out.append({"t": t, "chi": chi, "chi_dot": chi_dot, "tau": tau, "segment": seg.astype(np.int64),
                    "flight": np.full(n, f), "payload_mass": np.full(n, grams / 1000), "attached": np.ones(n, bool)})
    train = {k: np.concatenate([o[k] for o in out]) for k in out[0]}
    d = c["derivative"]
    train["H"], _ = residual_labels(train["tau"], train["chi_dot"], train["segment"], 1 / c["log_hz"], d["method"],
                                   mbar=ARM.mbar)
    val = {k: v[: int(c["validation"]["duration_s"] * c["log_hz"])].copy() for k, v in train.items()}
    val["segment"] = np.zeros(len(val["t"]), dtype=np.int64)
    val["flight"] = np.zeros(len(val["t"]), dtype=np.int64)
    return train, val, {"flights": []}


def cfg(tmp_path, **kw):
    c = {"root": str(tmp_path / "ds"), "flight_s": 20.0, "payloads_g": [0, 200], "segment_s": 2.0,
         "validation": {"payload_g": 100, "duration_s": 4.0}, "processes": 1}
    c.update(kw)
    return c


# ------------------------------------------------------------------------------ trajectories --
def test_random_trajectory_bounds_speed_and_analytic_derivatives():
    tr = RandomSinusoidTrajectory(seed=3)
    ts = np.arange(0, 300, 0.05)
    chi, v, a = tr.evaluate(ts)
    assert chi[:, 0].min() >= -2 and chi[:, 0].max() <= 2 and chi[:, 2].min() >= 0.8 and chi[:, 2].max() <= 2.5
    assert np.degrees(chi[:, 6]).min() >= -60 - 1e-9 and np.degrees(chi[:, 7]).max() <= 100 + 1e-9
    assert np.linalg.norm(v[:, :3], axis=1).max() >= 1.5
    h = 1e-5
    for t in (2.0, 37.3):  # inside the start blend and after it
        assert np.allclose((tr(t + h)[0] - tr(t - h)[0]) / (2 * h), tr(t)[1], atol=1e-6)
        assert np.allclose((tr(t + h)[1] - tr(t - h)[1]) / (2 * h), tr(t)[2], atol=1e-6)
    assert np.allclose(tr(0.0)[1], 0) and not np.allclose(RandomSinusoidTrajectory(4)(50)[0], tr(50)[0])
    lem = LemniscateTrajectory()
    assert np.allclose((lem(9 + h)[1] - lem(9 - h)[1]) / (2 * h), lem(9)[2], atol=1e-6)


# ------------------------------------------------------------------------------------ labels --
def test_labels_savgol_central_and_no_cross_segment_smoothing():
    dt = 0.01
    t = np.arange(400) * dt
    x = np.stack([np.sin(2 * t)] * 8, 1)
    seg = np.zeros(400, dtype=np.int64)
    for m in ("savgol", "central"):
        d = differentiate(x, seg, dt, m)
        assert np.abs(d[5:-5] - 2 * np.cos(2 * t)[5:-5, None]).max() < 1e-3
    # A jump at a segment boundary must not leak into the neighbouring segment's derivative.
    y = np.where(t[:, None] < 2.0, 0.0, 5.0) * np.ones((1, 8))
    seg2 = (t >= 2.0).astype(np.int64)
    assert np.abs(differentiate(y, seg2, dt, "savgol")).max() < 1e-9
    H, acc = residual_labels(np.ones((400, 8)), x, seg, dt, mbar=ARM.mbar)
    assert np.allclose(H, 1 - ARM.mbar_array * acc)
    with pytest.raises(ValueError, match="method"):
        differentiate(x, seg, dt, "spline")


def test_savgol_is_the_least_squares_polynomial_slope_per_segment():
    """Against an independent reference: at every sample, the slope of the degree-3 least-squares polynomial over
    the 21 samples around it (the segment's first/last full window near its ends); central differences in segments
    shorter than the window."""
    rng = np.random.default_rng(0)
    lengths = [50, 5, 30, 21, 1, 100]
    seg = np.repeat(np.arange(6), lengths)
    x = rng.standard_normal((len(seg), 3))
    dt, w, h = 0.01, 21, 10
    got = differentiate(x, seg, dt, "savgol", w, 3)
    b = np.r_[0, np.cumsum(lengths)]
    for s, e in zip(b[:-1], b[1:]):
        for i in range(s, e):
            if e - s >= w:
                lo = min(max(i - h, s), e - w)
                coef = np.polynomial.polynomial.polyfit((np.arange(lo, lo + w) - i) * dt, x[lo:lo + w], 3)
                ref = coef[1]  # d/dt of the fit at the sample itself
            elif e - s > 1:
                ref = np.gradient(x[s:e], dt, axis=0)[i - s]
            else:
                ref = np.zeros(3)
            assert np.allclose(got[i], ref, atol=1e-8), (s, e, i)


# ----------------------------------------------------------------------------------- windows --
def test_window_shapes_and_frame_alignment():
    n, L, S = 60, 4, 3
    arr = {"chi": np.arange(n)[:, None] * np.ones((1, 8)), "chi_dot": -np.arange(n)[:, None] * np.ones((1, 8)),
           "tau": 1000 + np.arange(n)[:, None] * np.ones((1, 8)), "H": 5000 + np.arange(n)[:, None] * np.ones((1, 8))}
    seg = np.zeros(n, dtype=np.int64)
    ends = window_starts(seg, L, S)
    assert ends[0] == L + 1 and ends[-1] == n - S
    fr, H = gather_windows(arr, ends, L, S)
    assert fr.shape == (len(ends), L + 1, 24) and H.shape == (len(ends), S, 8)
    t = ends[7]
    for k in range(L + 1):
        j = t - L + k
        assert fr[7, k, 0] == j and fr[7, k, 8] == -j and fr[7, k, 16] == 1000 + j - 1  # frame j holds tau_{j-1}
    assert list(H[7, :, 0]) == [5000 + t + s for s in range(S)]


def test_windows_never_cross_segments():
    rng = np.random.default_rng(0)
    seg = np.repeat(np.arange(12), rng.integers(1, 30, 12))
    L, S = 5, 4
    ends = window_starts(seg, L, S)
    brute = [t for t in range(L + 1, len(seg) - S + 1) if len(set(seg[t - L - 1: t + S])) == 1]
    assert list(ends) == brute and len(brute) > 0
    # A reused id after another segment is a different run.
    assert window_starts(np.array([0] * 20 + [1] * 3 + [0] * 20), L, S).max() < 43


# ----------------------------------------------------------------------------------- on disk --
def test_dataset_deterministic_and_seed_changes(tmp_path):
    a = load_or_generate(cfg(tmp_path, root=str(tmp_path / "a")), generator=synthetic)
    b = load_or_generate(cfg(tmp_path, root=str(tmp_path / "b")), generator=synthetic)
    c = load_or_generate(cfg(tmp_path, root=str(tmp_path / "c"), seed=1), generator=synthetic)
    for k in a.train:
        assert np.array_equal(a.train[k], b.train[k])
    assert (a.path / "train.npz").read_bytes() == (b.path / "train.npz").read_bytes()
    assert not np.array_equal(a.train["chi"], c.train["chi"]) and a.path.name != c.path.name
    meta = a.meta
    assert meta["schema"] == "aermani-flight/1" and meta["rates"]["log_hz"] == 100 and meta["MBAR"] == list(ARM.mbar)
    assert meta["vehicle"] == ARM.as_dict() and a.vehicle == ARM
    assert meta["arrays"]["train"]["chi"]["shape"] == [4000, 8] and "sim" in meta["config"]
    # Serving keys do not change the cache entry.
    assert sim_source.dataset_path(cfg(tmp_path, batch_size=7)) == sim_source.dataset_path(cfg(tmp_path))


def _good(tmp_path):
    return load_or_generate(cfg(tmp_path), generator=synthetic).path


def test_truncated_file_refused_naming_file_and_field(tmp_path):
    p = _good(tmp_path)
    f = p / "train.npz"
    data = f.read_bytes()
    members = json.loads((p / "meta.json").read_text())["files"]["train.npz"]["members"]
    cut = (members["chi"][0] + members["chi"][1]) // 2
    f.write_bytes(data[:cut])
    with pytest.raises(DatasetError, match=r"train\.npz.*truncated.*'chi'"):
        load_dataset(p)


def test_nan_file_refused_naming_file_and_field(tmp_path):
    p = _good(tmp_path)
    with np.load(p / "validation.npz") as z:
        arrs = {k: z[k] for k in z.files}
    arrs["tau"][3, 2] = np.nan
    store._write_npz(p / "validation.npz", arrs)
    with pytest.raises(DatasetError, match=r"validation\.npz.*'tau'.*non-finite"):
        load_dataset(p)
    with pytest.raises(DatasetError, match=r"validation\.npz.*'tau'.*non-finite"):
        load_or_generate(cfg(tmp_path), generator=synthetic)  # the cache does not hide it


def test_missing_field_and_crc_refused(tmp_path):
    p = _good(tmp_path)
    with np.load(p / "train.npz") as z:
        arrs = {k: z[k] for k in z.files if k != "H"}
    store._write_npz(p / "train.npz", arrs)
    with pytest.raises(DatasetError, match=r"train\.npz.*'H'"):
        load_dataset(p)


def test_atomic_write_leaves_no_partial_and_keeps_good(tmp_path, monkeypatch):
    c = cfg(tmp_path)
    train, val, _ = synthetic(sim_source.with_sim_params(__import__("aermani.data.config", fromlist=["x"]).resolve(c)))
    target = tmp_path / "ds" / "x"
    real = store._write_npz
    calls = {"n": 0}

    def failing(path, arrays):
        calls["n"] += 1
        if calls["n"] == 2:  # validation.npz: after train.npz was written
            raise OSError("disk full (simulated)")
        return real(path, arrays)

    monkeypatch.setattr(store, "_write_npz", failing)
    with pytest.raises(OSError, match="disk full"):
        write_dataset(target, train, val, {"schema": "aermani-flight/1"})
    assert not target.exists() and list((tmp_path / "ds").iterdir()) == []
    stale = tmp_path / "ds" / f".tmp-{target.name}-999999999-abcd"  # a SIGKILLed generator's leftovers
    stale.mkdir()
    store.remove_stale_tmp(target)
    assert not stale.exists()
    monkeypatch.setattr(store, "_write_npz", real)
    write_dataset(target, train, val, {"schema": "aermani-flight/1"})
    good = (target / "train.npz").read_bytes()
    calls["n"] = 0
    monkeypatch.setattr(store, "_write_npz", failing)
    bad = {k: v.copy() for k, v in train.items()}
    bad["chi"] += 1
    with pytest.raises(OSError):
        write_dataset(target, bad, val, {"schema": "aermani-flight/1"}, overwrite=True)
    with pytest.raises(FileExistsError):
        write_dataset(target, bad, val, {"schema": "aermani-flight/1"})
    assert (target / "train.npz").read_bytes() == good and len(list((tmp_path / "ds").iterdir())) == 1
    load_dataset(target)


# ---------------------------------------------------------------------------------------- csv --
def test_csv_round_trip_and_missing_column(tmp_path):
    ds = load_or_generate(cfg(tmp_path), generator=synthetic)
    tr = ds.train
    folder = tmp_path / "logs"
    folder.mkdir()
    for f in (0, 1):
        m = tr["flight"] == f
        write_csv(folder / f"flight{f}.csv", {k: v[m] for k, v in tr.items()}, ARM)
    got = load_csv_dataset(cfg(tmp_path, source="csv", path=str(folder))).train
    for k in ("t", "chi", "chi_dot", "tau", "H", "segment", "flight", "payload_mass", "attached"):
        assert np.array_equal(got[k], tr[k]), k
    dm = FlightDataModule(cfg(tmp_path, source="csv", path=str(folder), batch_size=32), SPEC)
    dm.setup()
    assert dm.validation_source == "heldout_segments" and dm.num_train_windows > 0
    assert next(iter(dm.train_dataloader()))["frames"].shape == (32, 11, 24)
    # Without a segment column: split at segment_s and at time gaps.
    m = tr["flight"] == 0
    one = {k: v[m] for k, v in tr.items()}
    one["t"] = one["t"] + (one["t"] >= 10.0) * 5.0  # a 5 s gap at 10 s
    write_csv(tmp_path / "gap.csv", one, ARM, include_segment=False)
    g = load_csv_dataset(cfg(tmp_path, source="csv", path=str(tmp_path / "gap.csv"), segment_s=3.0)).train
    assert g["segment"][999] != g["segment"][1000] and len(np.unique(g["segment"])) == 6
    text = (tmp_path / "gap.csv").read_text().replace("tau_yaw", "tau_psi", 1)
    (tmp_path / "bad.csv").write_text(text)
    with pytest.raises(ValueError, match="tau_yaw"):
        load_csv_dataset(cfg(tmp_path, source="csv", path=str(tmp_path / "bad.csv")))


def test_sources_pick_the_module_by_data_source(tmp_path):
    sim = sources.load(cfg(tmp_path), generator=synthetic)
    assert sim.path == sim_source.dataset_path(cfg(tmp_path))
    write_csv(tmp_path / "f.csv", {k: v[sim.train["flight"] == 0] for k, v in sim.train.items()}, ARM)
    csv = cfg(tmp_path, source="csv", path=str(tmp_path / "f.csv"))
    got = sources.load(csv, generator=synthetic)  # the generator is the simulator's stand-in: unused here
    assert got.path is None and np.array_equal(got.train["chi"], sim.train["chi"][sim.train["flight"] == 0])
    sources.check_before_work(csv)
    with pytest.raises(ValueError, match="serves data source 'sim', got source='csv'"):
        sim_source.load_or_generate(csv, generator=synthetic)
    (tmp_path / "f.csv").write_text((tmp_path / "f.csv").read_text().replace("tau_yaw", "tau_psi", 1))
    with pytest.raises(ValueError, match="tau_yaw"):
        sources.check_before_work(csv)
    (sim.path / "validation.npz").write_bytes(b"")
    with pytest.raises(DatasetError, match=r"validation\.npz.*data\.regenerate=true"):
        sources.check_before_work(cfg(tmp_path))


# -------------------------------------------------------------------------------- datamodule --
def test_datamodule_split_normalizer_and_batches(tmp_path):
    dm = FlightDataModule(cfg(tmp_path, batch_size=64, val_fraction=0.25), SPEC, generator=synthetic)
    dm.setup()
    assert dm.schema == "aermani-flight/1" and dm.dataset_meta["cache_key"] == dm.dataset.path.name
    tr = dm.dataset.train
    assert len(np.intersect1d(dm.train_segments, dm.val_segments)) == 0 and len(dm.val_segments) == 5
    assert set(np.unique(tr["segment"][dm.train_ends])) <= set(dm.train_segments)
    assert set(np.unique(tr["segment"][dm.val_ends])) <= set(dm.val_segments)
    # Normalizer from training windows only.
    F = frame_array(tr)
    tr_rows = np.zeros(len(F), bool)
    for t in dm.train_ends:  # every frame some training window shows (brute force)
        tr_rows[t - 10: t + 1] = True
    assert not tr_rows[np.isin(tr["segment"], dm.val_segments)].any()
    assert np.allclose(dm.normalizer.frame_mean.numpy(), F[tr_rows].mean(0), rtol=1e-4, atol=1e-4)
    assert not np.allclose(dm.normalizer.h_mean.numpy(), tr["H"].mean(0), atol=1e-3)
    b = next(iter(dm.train_dataloader()))
    assert b["frames"].shape == (64, 11, 24) and b["H"].shape == (64, 8, 8) and b["frames"].dtype == torch.float32
    # A batch equals the normalized physical windows.
    vb = next(iter(dm.val_dataloader()))
    fr, H = gather_windows(tr, dm.val_ends[:64], 10, 8)
    want = dm.normalizer.normalize_frames(torch.as_tensor(fr, dtype=torch.float32))
    assert torch.allclose(vb["frames"], want, atol=1e-4)
    assert torch.allclose(vb["H"], dm.normalizer.normalize_h(torch.as_tensor(H, dtype=torch.float32)), atol=1e-4)
    vf, vH = dm.validation_flight_windows()
    assert vf.shape[1:] == (11, 24) and vH.shape[1:] == (8, 8) and vf.dtype == np.float64 and len(vf) > 0
    f, h = dm.prepare_subset(100)
    assert f.shape == (100, 11, 24) and h.shape == (100, 8, 8) and dm.num_train_windows == len(dm.train_ends)


@pytest.mark.parametrize("kw, match", [
    ({"batch_size": 0}, "batch_size"),
    ({"source": "rosbag"}, "rosbag"),
    ({"payloads_g": [0, -200]}, "-200"),
    ({"physics_hz": 250}, "physics_hz"),
    ({"log_hz": 30}, "log_hz"),
    ({"derivative": {"method": "savgol", "window": 4}}, "window"),
    ({"source": "csv"}, "path"),
])
def test_bad_config_errors_before_work(tmp_path, kw, match):
    def boom(c):
        raise AssertionError("generation must not start")

    with pytest.raises(ValueError, match=match):
        FlightDataModule(cfg(tmp_path, **kw), SPEC, generator=boom)


@pytest.mark.parametrize("L, S", [(0, 8), (10, 0)])
def test_bad_window_errors(tmp_path, L, S):
    with pytest.raises(ValueError, match=f"must be >= 1, got {'L' if L < 1 else 'S'}=0"):
        FlightDataModule(cfg(tmp_path), types.SimpleNamespace(history=L, horizon=S))
    with pytest.raises(ValueError):
        window_starts(np.zeros(50, dtype=np.int64), L, S)


# ---------------------------------------------------------------------------- with simulator --
sim_available = pytest.importorskip  # keep the name for readability below


def _sim_cfg(tmp_path, **kw):
    c = {"root": str(tmp_path / "sim"), "flight_s": 8.0, "payloads_g": [0, 400], "segment_s": 4.0,
         "validation": {"payload_g": 100, "duration_s": 4.0}, "processes": 2}
    c.update(kw)
    return c


def test_sim_generation_deterministic_for_seed(tmp_path):
    pytest.importorskip("aermani.sim.vehicle")
    a = load_or_generate(_sim_cfg(tmp_path, root=str(tmp_path / "a")))
    b = load_or_generate(_sim_cfg(tmp_path, root=str(tmp_path / "b"), processes=1))
    c = load_or_generate(_sim_cfg(tmp_path, root=str(tmp_path / "c"), seed=5))
    assert len(a.train["t"]) == 1600 and len(a.validation["t"]) == 400
    for split in ("train", "validation"):
        for k in getattr(a, split):
            assert np.array_equal(getattr(a, split)[k], getattr(b, split)[k]), (split, k)
    assert (a.path / "train.npz").read_bytes() == (b.path / "train.npz").read_bytes()
    assert not np.array_equal(a.train["chi"], c.train["chi"])
    assert a.validation["attached"].all() and np.allclose(a.validation["payload_mass"], 0.1)
    assert not a.train["attached"][a.train["flight"] == 0].any()


def test_hover_residual_matches_carried_weight():
    pytest.importorskip("aermani.sim.vehicle")
    from aermani.data import config as dcfg
    from aermani.data.collect import add_labels, fly
    from aermani.sim.params import SimParams

    c = sim_source.with_sim_params(dcfg.resolve({"sim": {"effects": {"sensor_noise": True, "wind": False}}}))
    job = {"split": "train", "flight": 0, "chunk": 0, "t0": 0.0, "duration_s": 16.0, "payload_kg": 0.4,
           "attach_all": False, "events": [(8.0, "attach")], "traj_kind": "hover", "traj_kwargs": {},
           "traj_seed": 0, "sim_seed": 1}
    log = add_labels(fly(job, c), c, 0)
    m0 = SimParams.from_dict(c["sim"]).nominal_total_mass
    t = log["t"]
    before = log["H"][(t > 5) & (t < 8), 2].mean()
    after = log["H"][(t > 13) & (t < 16), 2].mean()
    assert before == pytest.approx(m0 * GRAVITY, rel=0.04)
    assert after - before == pytest.approx(0.4 * GRAVITY, rel=0.1)
    assert log["attached"][t > 8.5].all() and not log["attached"][t < 7.9].any()


def test_generate_and_plot_cli(tmp_path, capsys):
    pytest.importorskip("aermani.sim.vehicle")
    from aermani.data import generate, plot

    args = ["data.flight_s=4", "data.payloads_g=[200]", "data.segment_s=2", "data.validation.duration_s=2",
            "data.processes=1", "--root", str(tmp_path)]
    assert generate.main(args) == 0
    out = capsys.readouterr().out
    path = out.split()[1]
    assert "400 samples" in out and (tmp_path / path.split("/")[-1] / "meta.json").is_file()
    assert plot.main([path, "--out", str(tmp_path / "f.png")]) == 0
    assert (tmp_path / "f.png").stat().st_size > 10_000
    assert generate.main(["data.physics_hz=250", "--root", str(tmp_path)]) == 2
    assert "physics_hz" in capsys.readouterr().err
    assert generate.main(["data.flihgt_s=4", "--root", str(tmp_path)]) == 2  # Hydra's own check, one line
    err = capsys.readouterr().err
    assert "flihgt_s" in err and len(err.strip().splitlines()) == 1


def test_python_defaults_and_the_composed_yaml_are_one_dataset():
    """DataConfig's defaults and conf/data/sim.yaml (through Hydra, as train.py composes it) key the same cache
    entry, the one the published results were made with (experiments/results/zoo.md: edd422d0b4e89f52)."""
    from omegaconf import OmegaConf

    from aermani.data import config as dcfg
    from conftest import compose_config

    composed = OmegaConf.to_container(compose_config("train").data, resolve=True)
    keys = {dcfg.cache_key(sim_source.with_sim_params(dcfg.resolve(c))) for c in (composed, {})}
    assert keys == {"edd422d0b4e89f52"}
    with pytest.raises(ValueError, match="data.flight_s: .*'abc'"):
        dcfg.resolve({"flight_s": "abc"})
    with pytest.raises(ValueError, match="unknown data key 'validation.bogus'; allowed: payload_g, duration_s"):
        dcfg.resolve({"validation": {"bogus": 1}})


def test_training_order_follows_the_shuffle_seed_and_the_split_does_not(tmp_path):
    def first_batch(shuffle_seed):
        dm = FlightDataModule(cfg(tmp_path, batch_size=64, val_fraction=0.25), SPEC, generator=synthetic,
                              shuffle_seed=shuffle_seed)
        dm.setup()
        return dm, next(iter(dm.train_dataloader()))["frames"]

    dm0, a = first_batch(0)
    dm0b, a_again = first_batch(0)
    dm1, b = first_batch(1)
    assert torch.equal(a, a_again)  # one seed, one order
    assert not torch.equal(a, b)  # another training seed sees other batches
    assert np.array_equal(dm0.train_segments, dm1.train_segments)  # on the same split
