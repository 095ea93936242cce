"""NanoBench Crazyflie 2.1 flight logs (``data=nanobench data.path=<folder>``) as a FlightDataset.

The public NanoBench release (BSD-3, S. I. Ullah and J. Baca, 2026) logs a Crazyflie 2.1 under Vicon: one CSV per
flight (plain or gzip, 51 columns, one row per Vicon sample at 100 Hz) with, for the path families, a
``<name>_metadata.yaml`` beside it (or ``metadata.yaml`` in the flight's folder). Every ``*.csv`` / ``*.csv.gz`` under
``path`` is one flight, named by its file (``aligned.csv``: by its folder; ``rep01`` reads as ``rep1``) and its
controller, told by the log itself (Mellinger flights leave the ``pid_controller_*`` columns at 0 in the air).

What each sample holds (vehicle: conf/vehicle/crazyflie.yaml, n = 0, chi in R^6):

- chi_t     Vicon position [m] and the Z-Y-X Euler angles of the Vicon quaternion [rad] (yaw unwrapped along the
            flight), row t.
- chi_dot_t CAUSAL: the derivative at t of the least-squares quadratic through rows t-8..t of chi
            (``causal_derivative``: a one-sided Savitzky-Golay differentiator), so no input reaches past t. The
            release's vx vy vz are a centred filter of the position (they reach past t) and are not read.
- tau_t     the world force [N] and the torques conjugate to the Euler angles [N m] that the four motor PWMs of row
            t give through the vehicle's nominal model (``actuation`` of conf/vehicle/crazyflie.yaml: per-motor
            thrust f(u), yaw torque q(f), motor positions), rotated with the attitude of row t:
            F = R(eta) (0, 0, sum f), tau_eta = W(eta)^T M_body.
- H_t       tau_t - Mbar chi_ddot_t (paper eq. 4), chi_ddot by the simulator's rule (data config ``derivative``,
            labels.differentiate: Savitzky-Golay 21/3 by default) applied to a centred velocity of chi (the same
            rule once more): H_t uses rows t-20..t+20 of chi and the PWM and attitude of row t. Labels may reach past
            t; model inputs may not: the frame at t is (chi_t, chi_dot_t, tau_{t-1}), rows <= t only.
- vbat      the logged battery voltage of row t [V]: analysis only, never a model input.

Rows kept (stated rules, applied per flight):
- Airborne: from the first row where all four PWMs exceed ``PWM_ON`` and z > ``AIRBORNE_Z_M`` to the last such row,
  then ``TRIM_S`` more cut at both ends (the climb out of and the descent into ground effect, the motors' spin-up).
  A flight with fewer than ``MIN_FLIGHT_S`` airborne seconds (motors at 0, or never above the height) is skipped
  with one warning naming it.
- The onboard signals were resampled onto the Vicon rows by linear interpolation between their own samples (PWM at
  about 90 Hz, voltage at about 10 Hz). Where the motor log dropped out, the release interpolates across the gap:
  a run of ``STALE_ROWS`` or more rows over which all four PWMs move on one straight line holds no fresh command, so
  those rows are cut. Time steps longer than 1.5 rows (missed Vicon frames) split a flight too.
- Each remaining piece is one segment (windows never cross one); its first CAUSAL_WINDOW - 1 rows are dropped (no
  causal velocity yet), and a piece shorter than ``MIN_SEGMENT_S`` is dropped.

The dataset's ``train`` split holds the training flights of the chosen split (``data.split``,
data/nanobench_splits.py) with its validation flights held out whole (meta ``heldout_flights``); ``validation`` holds
its test flights, which the open-loop evaluation scores.
"""

from __future__ import annotations

import gzip
import logging
import re
from pathlib import Path

import numpy as np

from aermani.data import config as dcfg
from aermani.data import nanobench_splits
from aermani.data.labels import differentiate, segment_bounds
from aermani.data.store import DatasetError, FlightDataset, base_meta, coerce, verify_arrays
from aermani.vehicle import load_vehicle, vehicle_from_config

log = logging.getLogger(__name__)

MOTOR_COLS = ("motor_motor_m1", "motor_motor_m2", "motor_motor_m3", "motor_motor_m4")
QUAT_COLS = ("qx", "qy", "qz", "qw")  # Vicon attitude, scalar last
PID_COLS = ("pid_controller_roll", "pid_controller_pitch", "pid_controller_yaw", "pid_controller_cmd_thrust")
REQUIRED_COLS = ("t", "px", "py", "pz", *QUAT_COLS, *MOTOR_COLS, "pwr_pm_vbat", *PID_COLS)
LOG_HZ = 100.0  # the release's Vicon rows (data.log_hz is checked against every log)
PWM_ON = 1000.0  # the release's own loader calls a row "in flight" above this motor command
AIRBORNE_Z_M = 0.25  # above about five rotor diameters (45 mm props): out of ground effect
TRIM_S = 1.0
MIN_FLIGHT_S = 5.0
STALE_ROWS = 5
MIN_SEGMENT_S = 1.0
CAUSAL_WINDOW = 9
CAUSAL_ORDER = 2
CONTROLLERS = ("pid", "mellinger")
SPEEDS = ("slow", "medium", "fast")
_REP = re.compile(r"_rep0*(\d+)$")


class NanoBenchLogError(DatasetError):
    """A file under data.path is not a NanoBench log (missing or malformed column, another schema)."""


# ------------------------------------------------------------------------------------------------------ files --
def log_files(path) -> list[Path]:
    p = Path(path).expanduser()
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise NanoBenchLogError(f"data.path={str(path)!r}: no such file or folder (a NanoBench release folder)")
    files = sorted(f for f in p.rglob("*") if f.is_file() and f.name.endswith((".csv", ".csv.gz")))
    if not files:
        raise NanoBenchLogError(f"data.path={str(path)!r}: no *.csv or *.csv.gz files under it")
    return files


def _stem(path: Path) -> str:
    name = path.name
    return name[: -len(".csv.gz")] if name.endswith(".csv.gz") else name[: -len(".csv")]


def flight_name(path: Path) -> str:
    """B2_circle_slow_rep1 for .../B2_circle_slow_rep1.csv.gz and for .../B2_circle_slow_rep01/aligned.csv."""
    stem = _stem(path)
    if stem == "aligned":
        stem = path.parent.name
    return _REP.sub(lambda m: f"_rep{int(m.group(1))}", stem)


def metadata(path: Path) -> dict:
    """The flight's metadata YAML (``<stem>_metadata.yaml`` beside it, or ``metadata.yaml`` in its folder), {} if
    there is none. Read with yaml.safe_load: a file runs no code."""
    import yaml

    for m in (path.with_name(f"{_stem(path)}_metadata.yaml"), path.with_name("metadata.yaml")):
        if m.is_file():
            try:
                out = yaml.safe_load(m.read_text())
            except yaml.YAMLError as e:
                raise NanoBenchLogError(f"{m}: unreadable YAML ({str(e).splitlines()[0]})") from None
            return out if isinstance(out, dict) else {}
    return {}


def _sources_hint() -> str:
    return f"data sources: {', '.join(dcfg.SOURCES)}"


def read_log(path: Path) -> dict[str, np.ndarray]:
    """The columns of one log as float arrays; refuses a missing or non-numeric column, naming the file."""
    path = Path(path)
    opener = gzip.open if path.name.endswith(".gz") else open
    try:
        with opener(path, "rt") as f:
            header = [h.strip() for h in f.readline().strip().split(",")]
            missing = [c for c in REQUIRED_COLS if c not in header]
            if missing:
                raise NanoBenchLogError(f"{path}: column {missing[0]!r} missing (not a NanoBench log: it needs "
                                        f"{', '.join(REQUIRED_COLS)}); {_sources_hint()}")
            want = list(REQUIRED_COLS)
            idx = [header.index(c) for c in want]
            rows = [line.split(",") for line in f if line.strip()]
    except (OSError, EOFError, UnicodeDecodeError) as e:
        raise NanoBenchLogError(f"{path}: unreadable ({type(e).__name__}: {e}); {_sources_hint()}") from None
    if not rows:
        raise NanoBenchLogError(f"{path}: no data rows")
    out = {}
    for c, i in zip(want, idx):
        try:
            col = np.array([r[i] for r in rows], dtype=np.float64)
        except (ValueError, IndexError):
            bad = next(k for k, r in enumerate(rows) if not _is_number(r, i))
            raise NanoBenchLogError(f"{path}: column {c!r} is malformed at data row {bad + 1} "
                                    f"({(rows[bad][i].strip() if i < len(rows[bad]) else 'missing')!r}); "
                                    f"{_sources_hint()}") from None
        if not np.isfinite(col).all():
            bad = int(np.flatnonzero(~np.isfinite(col))[0])
            raise NanoBenchLogError(f"{path}: column {c!r} holds {col[bad]} at data row {bad + 1}; every value "
                                    "must be finite")
        out[c] = col
    steps = np.diff(out["t"])
    if (steps <= 0).any():
        bad = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise NanoBenchLogError(f"{path}: column 't' must increase, but data row {bad + 1} does not")
    return out


def _is_number(row: list, i: int) -> bool:
    try:
        float(row[i])
        return True
    except (ValueError, IndexError):
        return False


# -------------------------------------------------------------------------------------------------- geometry --
def euler_zyx(q: np.ndarray) -> np.ndarray:
    """(N, 3) roll, pitch, yaw [rad] (Z-Y-X) of unit quaternions (N, 4) given scalar last; yaw unwrapped."""
    x, y, z, w = (q[:, i] for i in range(4))
    n = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.unwrap(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
    return np.stack([roll, pitch, yaw], 1)


def rotation_zyx(eta: np.ndarray) -> np.ndarray:
    """(N, 3, 3) body-to-world rotations R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = np.cos(eta[:, 0]), np.sin(eta[:, 0])
    cp, sp = np.cos(eta[:, 1]), np.sin(eta[:, 1])
    cy, sy = np.cos(eta[:, 2]), np.sin(eta[:, 2])
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
        np.stack([-sp, cp * sr, cp * cr], -1),
    ], 1)


def euler_rate_matrices(eta: np.ndarray) -> np.ndarray:
    """(N, 3, 3) W(eta) with omega_body = W eta_dot (conventions.euler_rate_matrix, vectorized)."""
    sr, cr = np.sin(eta[:, 0]), np.cos(eta[:, 0])
    sp, cp = np.sin(eta[:, 1]), np.cos(eta[:, 1])
    one, zero = np.ones_like(sr), np.zeros_like(sr)
    return np.stack([np.stack([one, zero, -sp], -1), np.stack([zero, cr, sr * cp], -1),
                     np.stack([zero, -sr, cr * cp], -1)], 1)


def _poly(coeffs, x):
    return sum(float(c) * x ** k for k, c in enumerate(coeffs))


def motor_thrusts(pwm: np.ndarray, actuation: dict) -> np.ndarray:
    """(N, 4) per-motor thrust [N] from the PWM commands through the nominal map; a stopped motor gives 0."""
    f = _poly(actuation["pwm_to_thrust"], np.asarray(pwm, dtype=np.float64))
    return np.where(pwm > 0, np.maximum(f, 0.0), 0.0)


def body_wrench(f: np.ndarray, actuation: dict) -> tuple[np.ndarray, np.ndarray]:
    """(collective thrust (N,), body moments (N, 3)) of per-motor thrusts (N, 4): M = sum r_i x (0, 0, f_i) plus
    each rotor's yaw reaction q(f_i) with its spin's sign."""
    pos = np.asarray(actuation["motor_positions"], dtype=np.float64)  # (4, 2) x forward, y left
    spin = np.asarray(actuation["motor_yaw_sign"], dtype=np.float64)  # +1: reaction torque about +z
    q = _poly(actuation["thrust_to_torque"], f) * (f > 0)
    m = np.stack([f @ pos[:, 1], -(f @ pos[:, 0]), q @ spin], 1)
    return f.sum(1), m


def nominal_tau(pwm: np.ndarray, eta: np.ndarray, actuation: dict) -> np.ndarray:
    """(N, 6) tau: world force (3) and torques conjugate to the Euler angles (3) that the PWMs (N, 4) give at the
    attitude eta (N, 3)."""
    thrust, m_body = body_wrench(motor_thrusts(pwm, actuation), actuation)
    force = rotation_zyx(eta)[:, :, 2] * thrust[:, None]
    tau_eta = np.einsum("nji,nj->ni", euler_rate_matrices(eta), m_body)  # W^T M_body
    return np.concatenate([force, tau_eta], 1)


def causal_derivative(x: np.ndarray, dt: float, window: int = CAUSAL_WINDOW, order: int = CAUSAL_ORDER) -> np.ndarray:
    """Derivative at row t of the least-squares polynomial of ``order`` through rows t-window+1..t (x (N, D), one
    segment): a one-sided Savitzky-Golay differentiator, evaluated at the newest row. The first window-1 rows are
    NaN (not enough past yet)."""
    x = np.asarray(x, dtype=np.float64)
    k = np.arange(window, dtype=np.float64) - (window - 1)  # row offsets t-window+1..t relative to t
    weights = np.linalg.pinv(np.vander(k, order + 1, increasing=True))[1] / dt  # d/dt of the fit at offset 0
    out = np.full_like(x, np.nan)
    n = len(x) - window + 1
    if n > 0:
        out[window - 1:] = sum(w * x[i: i + n] for i, w in enumerate(weights))
    return out


# ----------------------------------------------------------------------------------------------- row selection --
def airborne_span(cols: dict, hz: float = LOG_HZ) -> tuple[int, int] | None:
    """[start, end) of the rows kept as airborne (see the module docstring), None if the flight never flies."""
    pwm = np.stack([cols[c] for c in MOTOR_COLS], 1)
    up = (pwm > PWM_ON).all(1) & (cols["pz"] > AIRBORNE_Z_M)
    idx = np.flatnonzero(up)
    if len(idx) == 0:
        return None
    trim = int(round(TRIM_S * hz))
    s, e = int(idx[0]) + trim, int(idx[-1]) + 1 - trim
    return (s, e) if e - s >= MIN_FLIGHT_S * hz else None


def stale_command_rows(pwm: np.ndarray) -> np.ndarray:
    """(N,) True on rows inside a run of >= STALE_ROWS rows over which every motor's PWM lies on one line (the
    release interpolated across a gap in the motor log: no fresh command there)."""
    n = len(pwm)
    straight = np.zeros(n, bool)
    if n >= 3:
        d2 = np.abs(np.diff(pwm, 2, axis=0))
        straight[1:-1] = (d2 < 1e-6 * np.maximum(1.0, np.abs(pwm[1:-1]))).all(1)
    out = np.zeros(n, bool)
    b = segment_bounds(straight.astype(np.int8))
    for s, e in zip(b[:-1], b[1:]):
        if straight[s] and e - s >= STALE_ROWS:
            out[max(0, s - 1): min(n, e + 1)] = True  # the run's end points lie on the same line
    return out


def controller_of(cols: dict, span: tuple[int, int]) -> str:
    """'mellinger' when no pid_controller_* column moves in the air (they stay 0, or hold a value logged before
    take-off), else 'pid'."""
    s, e = span
    idle = all(np.ptp(cols[c][s:e]) == 0 for c in PID_COLS)
    return "mellinger" if idle else "pid"


def speed_of(name: str) -> str | None:
    return next((s for s in SPEEDS if f"_{s}_" in f"{name}_"), None)


def family_of(name: str) -> str:
    parts = name.split("_")
    return "_".join(parts[1:-2] if speed_of(name) else parts[1:-1]) or name


# ----------------------------------------------------------------------------------------------------- flights --
def flight_arrays(path: Path, c: dict, actuation: dict, mbar: np.ndarray) -> tuple[dict | None, dict]:
    """(arrays of one flight's kept rows, info), arrays None when the flight never flies."""
    cols = read_log(path)
    name = flight_name(path)
    info = {"file": str(path), "name": name, "rows": int(len(cols["t"]))}
    hz = float(c["log_hz"])
    step = float(np.median(np.diff(cols["t"]))) if len(cols["t"]) > 1 else 1.0 / hz
    if abs(step * hz - 1.0) > 0.05:
        raise NanoBenchLogError(f"{path}: column 't' steps {step:.5f} s (median), not the 1/log_hz = {1 / hz:.5f} s "
                                "of data.log_hz")
    span = airborne_span(cols, hz)
    if span is None:
        return None, info
    ctrl = controller_of(cols, span)
    info.update(controller=ctrl, key=f"{ctrl}/{name}", speed=speed_of(name), family=family_of(name))
    meta = metadata(path)
    if meta:
        info["metadata"] = {k: meta[k] for k in ("trajectory_id", "trajectory_type", "params",
                                                 "battery_voltage_start", "battery_voltage_end") if k in meta}
    s, e = span
    dt = 1.0 / hz
    t = cols["t"] - cols["t"][0]
    keep = np.zeros(len(t), bool)
    keep[s:e] = True
    pwm = np.stack([cols[c] for c in MOTOR_COLS], 1)
    keep &= ~stale_command_rows(pwm)
    new_piece = np.concatenate([[True], np.diff(t) > 1.5 * dt])  # a missed Vicon frame starts a new piece
    piece = np.cumsum(new_piece | np.concatenate([[True], keep[1:] != keep[:-1]]))

    eta = euler_zyx(np.stack([cols[k] for k in QUAT_COLS], 1))
    chi = np.concatenate([np.stack([cols["px"], cols["py"], cols["pz"]], 1), eta], 1)
    tau = nominal_tau(pwm, eta, actuation)
    d = c["derivative"]
    seg_out, parts = 0, []
    for a, b in zip(segment_bounds(piece)[:-1], segment_bounds(piece)[1:]):
        if not keep[a] or b - a < CAUSAL_WINDOW - 1 + MIN_SEGMENT_S * hz:
            continue
        sl = slice(a, b)
        seg = np.zeros(b - a, dtype=np.int64)
        chi_dot = causal_derivative(chi[sl], dt)
        v_centred = differentiate(chi[sl], seg, dt, d["method"], d.get("window", 21), d.get("order", 3))
        chi_ddot = differentiate(v_centred, seg, dt, d["method"], d.get("window", 21), d.get("order", 3))
        r = slice(CAUSAL_WINDOW - 1, None)
        parts.append({"t": t[sl][r], "chi": chi[sl][r], "chi_dot": chi_dot[r], "tau": tau[sl][r],
                      "H": tau[sl][r] - mbar * chi_ddot[r], "chi_ddot": chi_ddot[r],
                      "vbat": cols["pwr_pm_vbat"][sl][r], "segment": seg[r] + seg_out})
        seg_out += 1
    if not parts:
        return None, info
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    info.update(samples=int(len(out["t"])), segments=seg_out, airborne_s=round((e - s) / hz, 2),
                vbat_mean=float(np.mean(cols["pwr_pm_vbat"][s:e])))
    return out, info


# ------------------------------------------------------------------------------------------------------ vehicle --
ACTUATION_KEYS = ("pwm_to_thrust", "thrust_to_torque", "motor_positions", "motor_yaw_sign")


def crazyflie(data_vehicle=None):
    """The vehicle whose nominal model turns the PWMs into tau: the data config's (conf/data/nanobench.yaml sets
    crazyflie); refused in one line when it has joints or lacks one of ACTUATION_KEYS."""
    v = load_vehicle("crazyflie") if data_vehicle is None else vehicle_from_config(data_vehicle, "data.vehicle")
    missing = [k for k in ACTUATION_KEYS if k not in (v.actuation or {})]
    if v.n_joints or missing:
        why = f"joints {list(v.joint_names)}" if v.n_joints else f"no actuation key(s) {missing}"
        raise ValueError(f"data=nanobench needs a quadrotor vehicle with a nominal actuation model "
                         f"(data.vehicle=crazyflie); vehicle {v.name!r} has {why}")
    return v


# ------------------------------------------------------------------------------------------------------ dataset --
_LAST_READ: dict = {}  # the last read_flights result, keyed by its files' (name, size, mtime) and the config


def read_flights(path, c: dict, cache_root: Path | None = None, write_cache: bool = True
                 ) -> dict[str, tuple[dict, dict]]:
    """{key: (arrays, info)} of every log under ``path`` that flies; the ones that never fly are skipped with one
    warning naming them. A second call on unchanged files with the same settings returns the first's result (a run
    checks its data before any work, then loads it: the files are read once); with ``cache_root``, so does a later
    process (data/parsed_logs.py). ``write_cache=False`` (a check before work: a refused run writes nothing) leaves
    the entry to the next call that may write."""
    import json

    from aermani.data import labels, parsed_logs

    v = crazyflie(c.get("vehicle"))
    files = log_files(path)
    key = json.dumps([[(str(f), f.stat().st_size, f.stat().st_mtime_ns) for f in files], c.get("log_hz"),
                      c.get("derivative"), v.as_dict()], sort_keys=True, default=str)
    if _LAST_READ.get("key") == key:
        unsaved = _LAST_READ.get("unsaved")
        if write_cache and unsaved is not None:
            parsed_logs.save(*unsaved)
            _LAST_READ["unsaved"] = None
        return _LAST_READ["flights"]
    readers = (Path(__file__), Path(labels.__file__))
    entry = None if cache_root is None else parsed_logs.entry(cache_root, key, files, readers)
    cached = None if entry is None else parsed_logs.load(entry)
    flights, skipped = cached if cached is not None else _parse(files, c, v)
    unsaved = (entry, flights, skipped) if entry is not None and cached is None else None
    if write_cache and unsaved is not None:
        parsed_logs.save(*unsaved)
        unsaved = None
    if skipped:
        log.warning("skipped %d NanoBench log(s) that never fly (less than %g s with every motor above %g PWM and "
                    "z above %g m): %s", len(skipped), MIN_FLIGHT_S, PWM_ON, AIRBORNE_Z_M, ", ".join(skipped))
    if not flights:
        raise NanoBenchLogError(f"data.path={str(path)!r}: no log under it flies")
    _LAST_READ.update(key=key, flights=flights, unsaved=unsaved)
    return flights


def _parse(files: list[Path], c: dict, v) -> tuple[dict, list[str]]:
    """(flights that fly by key, names of the logs that never do)."""
    flights, skipped = {}, []
    for f in files:
        arrays, info = flight_arrays(f, c, v.actuation, v.mbar_array)
        if arrays is None:
            skipped.append(info["name"])
            continue
        if info["key"] in flights:
            raise NanoBenchLogError(f"{f}: flight {info['key']!r} again (also {flights[info['key']][1]['file']}); "
                                    "each flight must appear once under data.path")
        flights[info["key"]] = (arrays, info)
    return flights, skipped


def survey(path, derivative: dict | None = None) -> list[dict]:
    """The infos of every flight under ``path`` that flies (what nanobench_splits.derive reads)."""
    c = {"log_hz": LOG_HZ, "derivative": derivative or {"method": "savgol", "window": 21, "order": 3}}
    return [info for _, info in read_flights(path, c).values()]


def _concat(parts: list[tuple[int, dict]]) -> dict:
    """Flights (flight id, arrays) as one array set, segment ids made unique and increasing."""
    out, seg = [], 0
    for fid, a in parts:
        n = len(a["t"])
        out.append({**a, "segment": a["segment"] + seg, "flight": np.full(n, fid, dtype=np.int64),
                    "payload_mass": np.zeros(n), "attached": np.zeros(n, bool),
                    "trajectory_family": np.full(n, -1, dtype=np.int64)})
        seg = int(out[-1]["segment"][-1]) + 1
    return {k: np.concatenate([p[k] for p in out]) for k in out[0]}


def load_nanobench_dataset(data_cfg, write_cache: bool = True) -> FlightDataset:
    """The split's training flights (validation flights held out whole: meta ``heldout_segments``) and its test
    flights (the ``validation`` arrays, scored open loop). Read from the logs, through the parsed-log cache under
    data.root (keyed by the files and the reader, so the logs stay the source of truth); ``write_cache=False``: the
    check before work, which writes nothing."""
    c = dcfg.resolve(data_cfg)
    split = nanobench_splits.check(c["split"])
    flights = read_flights(c["path"], c, dcfg.resolve_root(c["root"]), write_cache)
    keys = sorted(flights)
    present = {part: [k for k in split[part] if k in flights] for part in ("train", "validation", "test")}
    for part in ("train", "test"):
        if not present[part]:
            raise NanoBenchLogError(f"data.split={c['split']!r}: none of its {part} flights is under data.path="
                                    f"{c['path']!r} (it lists {len(split[part])}, e.g. {split[part][0]!r})")
    absent = [k for part in ("train", "test") for k in split[part] if k not in flights]
    if absent:
        log.warning("data.split=%s: %d of its flights are not under %s (e.g. %s); using the %d that are",
                    c["split"], len(absent), c["path"], absent[0], len(present["train"]) + len(present["test"]))
    if set(present["train"]) <= set(present["validation"]):
        raise NanoBenchLogError(f"data.split={c['split']!r}: every training flight under data.path is a validation "
                                "flight; no flight is left to train on")
    train = _concat([(keys.index(k), flights[k][0]) for k in present["train"]])
    test = _concat([(keys.index(k), flights[k][0]) for k in present["test"]])
    held_ids = [keys.index(k) for k in present["validation"]]
    train, test = coerce(train, "nanobench train"), coerce(test, "nanobench test")
    v = crazyflie(c["vehicle"])
    verify_arrays(train, f"nanobench {c['path']} train", v)
    verify_arrays(test, f"nanobench {c['path']} test", v)
    meta = base_meta(c)
    meta.update(
        flights=[flights[k][1] for k in keys],
        split={"name": c["split"], **present},
        heldout_flights=present["validation"],
        heldout_segments=np.unique(train["segment"][np.isin(train["flight"], held_ids)]).tolist(),
        files={"logs": [flights[k][1]["file"] for k in keys]},
    )
    return FlightDataset(train, test, meta, None)
