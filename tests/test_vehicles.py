"""One pipeline for any vehicle: chi in R^(6+n), n from conf/vehicle (the simulated arm n = 2, the Crazyflie n = 0).

Every model is trained, saved, reloaded, scored open loop (Table I, CRPS), run online and exported (TorchScript) for
both, on small synthetic CSV logs whose residual is a known function of the state; the fused training kernels and
the native sampler are checked against the reference at n = 0.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from aermani.data.logs import write_csv
from aermani.vehicle import Vehicle, arm_vehicle, available, load_vehicle, vehicle_from_config
from conftest import compose_config
from reference64 import assert_within_float32_bound
from test_training_fast import assert_loss_and_grads_within_bound

ARM = arm_vehicle()
CF = load_vehicle("crazyflie")
DATA = Path(__file__).parent / "data"
VEHICLES = [CF, ARM]
SMALL = {
    "regime_diffusion": ["model.config.down_dims=[16,32]", "model.config.cond_dim=32", "model.config.time_dim=16"],
    "diffusion": ["model.config.down_dims=[16,32]", "model.config.cond_dim=32", "model.config.time_dim=16"],
    "mlp": ["model.config.hidden=[16,16]"],
    "gp": ["model.config.num_inducing=8"],
    "gpt2": ["model.config.n_layer=1", "model.config.n_embd=16", "model.config.n_head=2"],
    "sysid": ["model.config.degree=1"],
    "linear": [],
}


# ------------------------------------------------------------------------------------------------ the vehicles --
def test_shipped_vehicles_have_their_widths_and_mbar():
    assert set(available()) >= {"arm", "crazyflie"}
    assert ARM.chi_names == ("x", "y", "z", "roll", "pitch", "yaw", "alpha1", "alpha2")
    assert ARM.mbar == (2.0, 2.0, 2.0, 0.02, 0.02, 0.02, 0.05, 0.05)  # paper Table III
    assert (ARM.chi_dim, ARM.frame_dim, ARM.h_dim) == (8, 24, 8) and ARM.actuation is None
    assert CF.joint_names == () and (CF.chi_dim, CF.frame_dim, CF.h_dim) == (6, 18, 6)
    assert CF.h_names == ("H1", "H2", "H3", "H4", "H5", "H6")
    act = CF.actuation
    assert CF.mbar == (act["mass"],) * 3 + tuple(act["inertia"])  # Mbar = diag(m, m, m, Jxx, Jyy, Jzz)
    assert vehicle_from_config(CF.as_dict()) == CF and vehicle_from_config("crazyflie") == CF
    assert vehicle_from_config(None) == ARM and CF != ARM


def test_crazyflie_actuation_is_physically_consistent():
    """The PWM map hovers the 27 g vehicle at about half of full scale, the yaw-torque coefficient is kT times the
    torque/thrust slope, and the motors sit arm_length from the centre in an X."""
    a = CF.actuation
    c0, c1, c2 = a["pwm_to_thrust"]
    u = np.linspace(0, a["pwm_max"], 1001)
    thrust = 4 * (c0 + c1 * u + c2 * u**2)
    assert np.all(np.diff(thrust) > 0)
    hover = u[np.searchsorted(thrust, a["mass"] * 9.81)] / a["pwm_max"]
    assert 0.4 < hover < 0.7 and thrust[-1] > 2 * a["mass"] * 9.81  # thrust-to-weight above 2
    assert a["kQ"] == pytest.approx(a["kT"] * a["thrust_to_torque"][1], rel=1e-5)
    pos = np.array(a["motor_positions"])
    assert pos.shape == (4, 2) and np.allclose(np.linalg.norm(pos, axis=1), a["arm_length"], rtol=1e-5)
    assert np.allclose(pos.sum(0), 0) and pos[0, 0] > 0 > pos[0, 1]  # M1 front-right


@pytest.mark.parametrize("d, match", [
    ({"name": "v", "mbar": [1, 1, 1, 1, 1]}, "mbar has 5 entries"),
    ({"name": "v", "mbar": [1, 1, 1, 1, 1, -1]}, "finite number > 0"),
    ({"name": "v", "joint_names": ["yaw"], "mbar": [1] * 7}, "repeat one another or a base coordinate"),
    ({"name": "v", "mbar": [1] * 6, "mass": 1}, r"unknown key\(s\) \['mass'\]"),
    ({"mbar": [1] * 6}, r"missing key\(s\) \['name'\]"),
    ({"name": "v", "mbar": [1] * 6, "actuation": [1]}, "actuation must be a mapping"),
    ({"name": "v", "mbar": 2.0}, "mbar must be a list of numbers"),
    ({"name": "v", "joint_names": "alpha1", "mbar": [1] * 7}, "joint_names must be a list of names"),
])
def test_bad_vehicle_is_refused_in_one_line(d, match):
    with pytest.raises(ValueError, match=match):
        Vehicle.from_dict(d)


def test_a_platform_file_extends_the_schema_and_states_name_and_mbar(tmp_path, monkeypatch):
    """A shipped YAML is read over VehicleConfig's defaults (joints none, actuation none); one that names no schema,
    or leaves out a value the schema has no default for, is refused naming the file or the key."""
    import aermani.vehicle as vehicle_module
    from aermani.vehicle import VehicleConfig

    monkeypatch.setattr(vehicle_module, "VEHICLE_DIR", tmp_path)
    (tmp_path / "quad_t1.yaml").write_text("defaults: [_schema, _self_]\nname: quad\nmbar: [1, 1, 1, 2, 2, 2]\n")
    quad = load_vehicle("quad_t1")
    assert (quad.joint_names, quad.actuation, quad.mbar) == ((), None, (1.0, 1.0, 1.0, 2.0, 2.0, 2.0))
    (tmp_path / "quad_t2.yaml").write_text("name: quad\nmbar: [1, 1, 1, 2, 2, 2]\n")
    with pytest.raises(ValueError, match=r"quad_t2.yaml: defaults must be \['_schema', '_self_'\].*got None"):
        load_vehicle("quad_t2")
    with pytest.raises(ValueError, match=r"missing key\(s\) \['name'\]"):
        VehicleConfig(mbar=[1.0] * 6)
    assert VehicleConfig(name="arm", joint_names=["alpha1", "alpha2"], mbar=list(ARM.mbar)).to_vehicle() == ARM


def test_unknown_vehicle_names_the_shipped_ones():
    with pytest.raises(ValueError, match="unknown vehicle 'hexa'; shipped: arm, crazyflie"):
        load_vehicle("hexa")


def test_the_simulator_refuses_another_vehicle_and_keeps_its_cache_key():
    from aermani.data import config as dcfg

    with pytest.raises(ValueError, match="vehicle=crazyflie: the simulator flies the arm vehicle only"):
        dcfg.resolve({"vehicle": CF.as_dict()})
    # the arm's simulated datasets keep the key they had before the vehicle was a setting
    assert dcfg.cache_key(dcfg.resolve({"vehicle": ARM.as_dict()})) == dcfg.cache_key(dcfg.resolve({}))


# ------------------------------------------------------------------------------------------- synthetic logs --
def synthetic_flight(vehicle: Vehicle, seed: int, seconds: float = 12.0, hz: int = 100) -> dict:
    """Smooth motion of every coordinate; tau = Mbar chi_ddot + H with H a known function of the state (a weight,
    drag, an attitude coupling), so every model has something to learn."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * hz)) / hz
    d = vehicle.chi_dim
    amp, w, ph = rng.uniform(0.2, 0.6, d), rng.uniform(0.5, 2.0, d), rng.uniform(0, 2 * np.pi, d)
    chi = amp * np.sin(w * t[:, None] + ph)
    chi_dot = amp * w * np.cos(w * t[:, None] + ph)
    chi_ddot = -amp * w**2 * np.sin(w * t[:, None] + ph)
    # Scaled by the vehicle's inertia per unit mass: torques its actuators can produce (data/bounds.py refuses
    # a CSV beyond 10x that; unscaled, 0.3 N m of yaw is 40x what a Crazyflie's rotors give).
    H = (-0.4 * chi_dot + 0.3 * np.sin(chi[:, [3]]) * np.ones(d)) * (vehicle.mbar_array / vehicle.mbar[0])
    H[:, 2] += vehicle.mbar[2] * 9.81
    tau = vehicle.mbar_array * chi_ddot + H
    return {"t": t, "chi": chi, "chi_dot": chi_dot, "tau": tau, "payload_mass": np.zeros(len(t))}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """{vehicle name: (training folder, validation file)} of CSV logs in that vehicle's columns."""
    out = {}
    for v in VEHICLES:
        root = tmp_path_factory.mktemp(f"logs_{v.name}")
        (root / "train").mkdir()
        for f in range(2):
            write_csv(root / "train" / f"flight{f}.csv", synthetic_flight(v, f), v)
        out[v.name] = (root / "train", write_csv(root / "validation.csv", synthetic_flight(v, 9, 6.0), v))
    return out


def overrides(v: Vehicle, logs: dict, out_dir) -> list[str]:
    train, val = logs[v.name]
    return [f"vehicle={v.name}", "data=csv", f"data.path={train}", f"data.validation_path={val}", "data.segment_s=4",
            "data.batch_size=32", "logger=none", "callbacks=none", "trainer.max_steps=2", "model.val_windows=32",
            "model.val_samples=2", "model.prepare_windows=256", f"paths.output_dir={out_dir}"]


def test_csv_columns_follow_the_vehicle(logs, tmp_path):
    from aermani.data.logs import load_csv_dataset

    header = logs["crazyflie"][1].read_text().splitlines()[0].split(",")
    assert header[:7] == ["t", "x", "y", "z", "roll", "pitch", "yaw"] and "alpha1" not in header
    ds = load_csv_dataset({"source": "csv", "path": str(logs["crazyflie"][0]), "vehicle": CF.as_dict()})
    assert ds.train["chi"].shape[1] == ds.train["H"].shape[1] == 6 and ds.vehicle == CF
    assert ds.meta["vehicle"] == CF.as_dict() and ds.meta["MBAR"] == list(CF.mbar)
    with pytest.raises(ValueError, match=r"missing column\(s\) \['alpha1', 'alpha2'.*vehicle 'arm'"):
        load_csv_dataset({"source": "csv", "path": str(logs["crazyflie"][0]), "vehicle": ARM.as_dict()})


# ------------------------------------------------------------------------- every model, every vehicle --
@pytest.mark.parametrize("v", VEHICLES, ids=lambda v: v.name)
@pytest.mark.parametrize("name", sorted(SMALL))
def test_every_model_trains_scores_runs_online_and_exports(name, v, logs, tmp_path, one_thread):
    from aermani.data.datamodule import FlightDataModule
    from aermani.eval.open_loop import metrics_h_dim, run_open_loop, table1_headers, table1_rows
    from aermani.runtime.artifact import load_artifact
    from aermani.runtime.batch import BatchPredictor
    from aermani.runtime.online import OnlinePredictor
    from aermani.training.run import train
    from omegaconf import OmegaConf

    cfg = compose_config("train", [f"model={name}", *SMALL[name], *overrides(v, logs, tmp_path)])
    assert np.isfinite(train(cfg))
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert sorted(k for k in metrics if k.startswith("val/rmse_norm/")) == [f"val/rmse_norm/{h}" for h in v.h_names]

    art = load_artifact(tmp_path / "predictor")  # rebuilt with no config at hand
    assert art.vehicle == v and (art.spec.frame_dim, art.spec.h_dim) == (v.frame_dim, v.h_dim)
    dm = FlightDataModule(OmegaConf.to_container(cfg.data, resolve=True), art.spec)
    frames, H = dm.validation_flight_windows()
    assert frames.shape[1:] == (art.spec.history + 1, v.frame_dim) and H.shape[2] == v.h_dim

    pred = BatchPredictor(tmp_path / "predictor", seed=0, backend="eager")
    m = run_open_loop(pred, frames[:40], H[:40], pred.h_std, n_samples=4, point_samples=2)
    assert metrics_h_dim(m) == v.h_dim and np.isfinite(m["open_loop/rmse_norm"])
    assert ("open_loop/crps" in m) == art.model.probabilistic
    rows = table1_rows(m, name)
    assert all(len(r) == len(table1_headers(v.h_dim)) for r in rows)

    online = OnlinePredictor(art, seed=0, **({"backend": "eager"} if art.model.is_diffusion else {}))
    d = v.chi_dim
    for f in frames[0]:
        online.push(f[:d], f[d:2 * d], f[2 * d:])
    h = online.estimate()
    assert h.shape == (d,) and np.all(np.isfinite(h))
    with pytest.raises(ValueError, match=f"expected {v.frame_dim}"):
        online.push(np.zeros(d + 1), np.zeros(d), np.zeros(d))

    from aermani.runtime.export import export_artifact

    ts = torch.jit.load(str(export_artifact(art, tmp_path / "m.pt")))
    assert json.loads(ts.meta_json)["vehicle"] == v.as_dict() and ts.h_dim == v.h_dim
    x = torch.as_tensor(frames[:3], dtype=torch.float32)
    out = ts(x, torch.zeros(ts.n_noise, 3, ts.horizon, ts.h_dim), 1) if art.model.is_diffusion else ts(x)
    assert out.shape == (3, art.spec.horizon, v.h_dim) and torch.isfinite(out).all()


def test_the_command_line_trains_and_scores_the_crazyflie(logs, tmp_path):
    """train.py and evaluate.py on the n = 0 vehicle: Table I has the six columns H1..H6; a closed loop of that
    checkpoint (the simulator flies the arm) and arm data for it are refused before any work."""
    from aermani.errors import UserError
    from aermani.eval.checks import check_evaluation
    from conftest import cli

    train, val = logs["crazyflie"]
    data = ["vehicle=crazyflie", "data=csv", f"data.path={train}", f"data.validation_path={val}",
            "data.segment_s=4", "data.batch_size=32"]
    cli("train.py", "model=mlp", *data, "trainer.max_steps=5", "logger=none", f"hydra.run.dir={tmp_path}/run",
        root=tmp_path)
    ckpt = tmp_path / "run" / "predictor"
    cli("evaluate.py", f"ckpt_path={ckpt}", "eval=open_loop", *data, f"hydra.run.dir={tmp_path}/eval", root=tmp_path)
    table = (tmp_path / "eval" / "table.md").read_text()
    assert "| method | H1 | H2 | H3 | H4 | H5 | H6 | mean |" in table and "H7" not in table
    with pytest.raises(UserError, match="flies the simulated arm vehicle; this checkpoint is vehicle 'crazyflie'"):
        check_evaluation(compose_config("eval", [f"ckpt_path={ckpt}", "eval=closed_loop"]))
    arm = ["data=csv", f"data.path={logs['arm'][0]}"]
    with pytest.raises(UserError, match="checkpoint vehicle 'crazyflie' .* does not match the data's 'arm'"):
        check_evaluation(compose_config("eval", [f"ckpt_path={ckpt}", "eval=open_loop", *arm]))


# ------------------------------------------------------------------------------------- kernels at n = 0 --
CF_SPEC_KW = dict(history=10, horizon=8, **CF.window_dims())


@pytest.mark.parametrize("name", ["regime_diffusion", "diffusion"])
def test_fused_training_kernels_match_the_reference_at_n0(name, one_thread):
    from aermani.models.base import WindowSpec, build_model

    torch.manual_seed(0)
    model = build_model(name, WindowSpec(**CF_SPEC_KW), down_dims=[16, 32], cond_dim=32, time_dim=16).train()
    frames, H = 2 * torch.randn(64, 11, CF.frame_dim), 2 * torch.randn(64, 8, CF.h_dim)
    assert_loss_and_grads_within_bound(model, frames, H, "fused")  # against float64 (tests/reference64.py)


def test_native_and_compiled_samplers_match_the_reference_at_n0():
    """The fast sampler's backends (the C++ loop where a compiler builds it) draw the reference reverse process's
    H^1 for the same generator at n = 0 (widths 18 and 6: no multiple of the kernels' vector width)."""
    from aermani.models.base import WindowSpec, build_model
    from aermani.accel.sampler.fast import FastDiffusionSampler

    torch.manual_seed(0)
    model = build_model("regime_diffusion", WindowSpec(**CF_SPEC_KW), down_dims=[16, 32]).eval()
    frames = torch.randn(3, 11, CF.frame_dim)
    with torch.no_grad():
        want = model.sample(frames, 1, torch.Generator().manual_seed(2), final_step=1)[0]
        backends = ["eager", "torchscript"] + (["native"] if shutil.which("c++") or shutil.which("g++") else [])
        for backend in backends:
            got = FastDiffusionSampler(model, batch=3, backend=backend, final_step=1)(
                frames, generator=torch.Generator().manual_seed(2))
            assert_within_float32_bound({backend: got}, model, frames, 1, 2, final_step=1)  # float64 reference
    assert want.shape == (3, 8, CF.h_dim) and want.abs().max() > 0


# ------------------------------------------------------------------------------------- stored before vehicles --
def test_a_predictor_written_before_vehicles_were_recorded_loads_as_the_arm():
    """tests/data/predictor_arm_v1.pt was written by the code before this change (its meta has no vehicle): it
    loads as the arm's, with the same predictions it gave then (tests/data/predictor_arm_v1_io.pt)."""
    from aermani.runtime.artifact import load_artifact, read_checkpoint

    path = DATA / "predictor_arm_v1.pt"
    assert "vehicle" not in read_checkpoint(path)["meta"]
    art = load_artifact(path)
    assert art.vehicle == ARM and art.spec.frame_dim == 24
    io = torch.load(DATA / "predictor_arm_v1_io.pt", weights_only=True)
    with torch.no_grad():
        h = art.normalizer.denormalize_h(art.model.predict(art.normalizer.normalize_frames(io["frames"]))[:, 0])
    assert torch.equal(h, io["H_t"])


def test_an_artifact_whose_widths_do_not_fit_its_vehicle_is_refused(tmp_path):
    from aermani.errors import UserError
    from aermani.runtime.artifact import load_artifact, read_checkpoint

    d = read_checkpoint(DATA / "predictor_arm_v1.pt")
    d["meta"]["vehicle"] = CF.as_dict()
    torch.save(d, tmp_path / "p.pt")
    with pytest.raises(UserError, match="frame_dim=24, h_dim=8 does not fit its vehicle 'crazyflie'"):
        load_artifact(tmp_path / "p.pt")


def _arm_dataset(path, **meta_changes):
    from aermani.data import config as dcfg
    from aermani.data.store import base_meta, write_dataset

    arrays = synthetic_flight(ARM, 0, 1.0)
    arrays.update(H=arrays["tau"], segment=np.zeros(100, np.int64), flight=np.zeros(100, np.int64),
                  attached=np.zeros(100, bool))
    meta = {**base_meta(dcfg.resolve({})), **meta_changes}
    return write_dataset(path, arrays, {k: v[:0] for k, v in arrays.items()}, {k: v for k, v in meta.items()
                                                                              if v is not None})


def test_a_dataset_written_before_vehicles_were_recorded_loads_as_the_arm(tmp_path):
    from aermani.data.store import load_dataset

    ds = load_dataset(_arm_dataset(tmp_path / "d", vehicle=None))
    assert "vehicle" not in ds.meta and ds.vehicle == ARM


def test_a_cached_simulation_labelled_with_another_arm_mbar_is_refused(tmp_path):
    from aermani.data.sim_source import load_cached
    from aermani.data.store import DatasetError

    path = _arm_dataset(tmp_path / "d", vehicle=None, MBAR=[3.0] * 8)
    with pytest.raises(DatasetError, match=r"labelled with Mbar \[3.0, .*data.regenerate=true to relabel"):
        load_cached(path)


def test_windows_of_another_vehicle_than_the_data_are_refused(logs):
    from aermani.data.datamodule import FlightDataModule
    from aermani.errors import UserError
    from aermani.models.base import WindowSpec

    data = {"source": "csv", "path": str(logs["crazyflie"][0]), "vehicle": CF.as_dict(), "segment_s": 4}
    dm = FlightDataModule(data, {"history": 10, "horizon": 8})
    assert (dm.spec.frame_dim, dm.spec.h_dim) == (18, 6)  # the widths come from the data's vehicle
    dm = FlightDataModule(data, WindowSpec(10, 8, **ARM.window_dims()))
    with pytest.raises(UserError, match="the data are vehicle crazyflie's .*window spec has frame_dim=24"):
        dm.setup()


def test_resume_refuses_a_checkpoint_of_another_vehicle():
    from aermani.runtime.artifact import read_checkpoint
    from aermani.training.resume import differences

    art = read_checkpoint(DATA / "predictor_arm_v1.pt")
    assert differences(art, 3, 2, "mlp", {**art["model_config"]}, vehicle=ARM) == []
    (diff,) = differences(art, 3, 2, "mlp", {**art["model_config"]}, vehicle=CF)
    assert diff.startswith("vehicle={'name': 'arm'") and "'name': 'crazyflie'" in diff
