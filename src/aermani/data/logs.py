"""Real-vehicle flight logs as plain CSV, trained through the same pipeline (``data=csv path=...``).

One flight per file; ``path`` is a file or a folder (every ``*.csv`` in it, sorted by name). A header
row names the columns (any order; extra columns are ignored; '#' lines are comments). The coordinate names are
the vehicle's (``data.vehicle``, conf/vehicle: x y z roll pitch yaw and its joints; the arm's shown here):

    t                                   time [s], increasing, uniform at log_hz (default 100 Hz)
    x y z roll pitch yaw alpha1 alpha2  chi: measured coordinates [m, rad], Euler Z-Y-X, then the joints
    x_dot ... alpha2_dot                chi_dot: Euler-angle rates and joint rates (one per coordinate)
    tau_x ... tau_alpha2                tau: the command sent at this sample [N, N m] (one per coordinate):
                                        world force, torques conjugate to the Euler angles, joint torques
  optional:
    payload_mass                        attached payload [kg] (analysis only; default 0)
    attached                            0/1 (analysis only; default payload_mass > 0)
    segment                             integer id; rows with one id must be contiguous. Default:
                                        a new segment at every time gap (> 1.5/log_hz) and every
                                        ``segment_s`` seconds.

H is computed here by labels.py (``derivative`` of the data config, the vehicle's Mbar), per segment, from chi_dot.
The training set is ``path``; the open-loop validation flight is ``validation_path`` when given,
otherwise empty (the DataModule then scores open loop on its held-out segments).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aermani.atomic_files import atomic_write
from aermani.data import config as dcfg
from aermani.data.bounds import first_violation, limits
from aermani.data.labels import residual_labels, segment_bounds
from aermani.data.store import FlightDataset, base_meta, coerce, verify_arrays
from aermani.vehicle import Vehicle, vehicle_from_config

OPTIONAL_COLS = ["payload_mass", "attached", "segment"]


def columns(vehicle: Vehicle) -> dict[str, list[str]]:
    """The vehicle's column names: {"chi": [x, ..], "chi_dot": [x_dot, ..], "tau": [tau_x, ..]}."""
    names = vehicle.chi_names
    return {"chi": list(names), "chi_dot": [f"{n}_dot" for n in names], "tau": [f"tau_{n}" for n in names]}


def required_columns(vehicle: Vehicle) -> list[str]:
    cols = columns(vehicle)
    return ["t", *cols["chi"], *cols["chi_dot"], *cols["tau"]]


def csv_files(path) -> list[Path]:
    p = Path(path).expanduser()
    if p.is_dir():
        files = sorted(p.glob("*.csv"))
        if not files:
            raise ValueError(f"no *.csv files in folder {p}")
        return files
    if not p.is_file():
        raise ValueError(f"CSV log path {p} does not exist")
    return [p]


def read_csv(path, vehicle: Vehicle) -> dict[str, np.ndarray]:
    """Columns of one CSV file as float arrays; raises ValueError naming a missing column."""
    path = Path(path)
    required = required_columns(vehicle)
    try:
        header = _header(path)
        if header is None:
            raise ValueError(f"{path}: empty CSV (no header row)")
        missing = [c for c in required if c not in header]
        if missing:
            raise ValueError(_schema_mismatch(path, header, missing, vehicle))
        try:
            data = np.loadtxt(path, delimiter=",", comments="#", skiprows=_header_line(path) + 1, ndmin=2,
                              encoding="utf-8")
        except ValueError as e:
            raise ValueError(f"{path}: unreadable numbers ({e})") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not a text file (byte {e.object[e.start:e.start + 1]!r} at offset {e.start} is "
                         f"not UTF-8); source csv reads comma-separated text with a header row naming the columns "
                         f"{required}") from None
    if data.shape[1] != len(header):
        raise ValueError(f"{path}: {data.shape[1]} values per row but {len(header)} header columns")
    cols = {h: data[:, i] for i, h in enumerate(header)}
    for c in required:
        if not np.isfinite(cols[c]).all():
            i = int(np.flatnonzero(~np.isfinite(cols[c]))[0])
            raise ValueError(f"{path}: column {c!r} holds {cols[c][i]} at {_where(path, i)}; every value of the "
                             "required columns must be finite")
    return cols


def _header(path: Path) -> list[str] | None:
    with open(path, encoding="utf-8") as f:
        for line in f:
            if line.strip() and not line.lstrip().startswith("#"):
                return [h.strip() for h in line.strip().split(",")]
    return None


def _schema_mismatch(path: Path, header: list[str], missing: list[str], vehicle: Vehicle) -> str:
    """A few missing columns are named; a header sharing less than half of them is another schema's log."""
    required = required_columns(vehicle)
    if len(missing) <= len(required) // 2:
        return f"{path}: missing column(s) {missing}; required for vehicle {vehicle.name!r}: {required}"
    shown = ", ".join(header[:6]) + (", ..." if len(header) > 6 else "")
    return (f"{path}: a log of another schema (its columns: {shown}; {len(required) - len(missing)} of the "
            f"{len(required)} this source needs for vehicle {vehicle.name!r}); the data sources are "
            f"{', '.join(dcfg.SOURCES)}: choose the one that reads it (data=<source>), or convert it to source "
            f"csv's columns {required}")


def _where(path: Path, row: int) -> str:
    """'data row r (line n)' of the file, both 1-based: the row as read, the line to open in an editor."""
    return f"data row {row + 1} (line {_data_line(path, row)})"


def _data_line(path: Path, row: int) -> int:
    """1-based line number of data row `row` (0-based), skipping what np.loadtxt skips: the header and any line
    that is blank or only a '#' comment."""
    seen = -1  # the header is the first such line
    with open(path, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if line.split("#", 1)[0].strip():
                if seen == row:
                    return n
                seen += 1
    return -1


def _header_line(path: Path) -> int:
    with open(path, encoding="utf-8") as f:
        for i, line in enumerate(f):
            if line.strip() and not line.lstrip().startswith("#"):
                return i
    return 0


def _check_bounds(path: Path, values: np.ndarray, names: list[str], bound: np.ndarray, why: str) -> None:
    hit = first_violation(values, bound)
    if hit is not None:
        row, comp, value = hit
        raise ValueError(f"{path}: column {names[comp]!r} holds {value:.6g} at {_where(path, row)}; physically "
                         f"possible: |{names[comp]}| <= {bound[comp]:.6g} ({why})")


def flight_from_csv(path, c: dict, flight: int, segment_start: int) -> dict:
    vehicle = vehicle_from_config(c["vehicle"], "data.vehicle")
    cols = read_csv(path, vehicle)
    names = columns(vehicle)
    bound = limits(vehicle, c.get("sim"))
    for key in ("chi", "chi_dot", "tau"):
        if key in bound:
            _check_bounds(path, np.stack([cols[k] for k in names[key]], 1), names[key], bound[key],
                          bound["why"][key])
    n = len(cols["t"])
    t = cols["t"]
    dt = 1.0 / float(c["log_hz"])
    steps = np.diff(t)
    if n > 1 and (steps <= 0).any():
        i = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise ValueError(f"{path}: column 't' must be strictly increasing, but t={t[i]!r} at {_where(path, i)} "
                         f"follows t={t[i - 1]!r}")
    if n > 1 and abs(np.median(steps) - dt) > 0.05 * dt:
        raise ValueError(f"{path}: median time step {np.median(steps):.5f} s does not match log_hz={c['log_hz']} "
                         f"({dt:.5f} s); resample the log or set data.log_hz")
    if "segment" in cols:
        seg_raw = cols["segment"].astype(np.int64)
        b = segment_bounds(seg_raw)
        if len(np.unique(seg_raw)) != len(b) - 1:
            raise ValueError(f"{path}: column 'segment' ids must be contiguous (an id reappears later)")
        seg = np.repeat(np.arange(len(b) - 1), np.diff(b))
    else:
        gap = np.concatenate([[0], np.cumsum(steps > 1.5 * dt)])  # new piece at each time gap
        seg_len = max(1, int(round(float(c["segment_s"]) * float(c["log_hz"]))))
        seg = np.zeros(n, dtype=np.int64)
        nxt = 0
        for s, e in zip(segment_bounds(gap)[:-1], segment_bounds(gap)[1:]):
            k = max(1, (e - s) // seg_len)
            seg[s:e] = nxt + np.minimum(np.arange(e - s) // seg_len, k - 1)
            nxt += k
    out = {
        "t": t,
        **{key: np.stack([cols[k] for k in names[key]], 1) for key in ("chi", "chi_dot", "tau")},
        "segment": segment_start + seg.astype(np.int64),
        "flight": np.full(n, flight, dtype=np.int64),
        "payload_mass": cols.get("payload_mass", np.zeros(n)),
    }
    out["attached"] = (cols["attached"] > 0.5) if "attached" in cols else out["payload_mass"] > 0
    d = c["derivative"]
    out["H"], out["chi_ddot"] = residual_labels(out["tau"], out["chi_dot"], out["segment"], dt, d["method"],
                                                d.get("window", 21), d.get("order", 3), mbar=vehicle.mbar)
    hit = first_violation(out["H"], bound["H"]) if "H" in bound else None
    if hit is not None:
        row, i, value = hit
        chi, chi_dot, tau = (names[k][i] for k in ("chi", "chi_dot", "tau"))
        raise ValueError(f"{path}: the label H{i + 1} = {tau} - Mbar {chi}_ddot (from {chi_dot}) reaches "
                         f"{value:.6g} at {_where(path, row)}; physically possible: |H{i + 1}| <= "
                         f"{bound['H'][i]:.6g} ({bound['why']['H']}); check {chi_dot} around that row")
    out["trajectory_family"] = np.full(n, -1, dtype=np.int64)
    return out


def load_flights(path, c: dict) -> dict:
    flights, seg = [], 0
    for i, f in enumerate(csv_files(path)):
        fl = flight_from_csv(f, c, i, seg)
        if len(fl["t"]):
            seg = int(fl["segment"][-1]) + 1
        flights.append(fl)
    return {k: np.concatenate([fl[k] for fl in flights]) for k in flights[0]}


def load_csv_dataset(data_cfg):
    """FlightDataset from CSV logs (not cached: the CSV files are the source of truth)."""
    c = dcfg.resolve(data_cfg)
    vehicle = vehicle_from_config(c["vehicle"], "data.vehicle")
    train = coerce(load_flights(c["path"], c), "csv train")
    verify_arrays(train, f"csv {c['path']}", vehicle)
    if c.get("validation_path"):
        val = coerce(load_flights(c["validation_path"], c), "csv validation")
        verify_arrays(val, f"csv {c['validation_path']}", vehicle)
    else:
        val = {k: v[:0] for k, v in train.items()}
    meta = base_meta(c)
    meta["files"] = {"train": [str(p) for p in csv_files(c["path"])]}
    return FlightDataset(train, val, meta, None)


def write_csv(path, arrays: dict, vehicle: Vehicle, include_segment: bool = True) -> Path:
    """Write one flight's arrays in this schema (full float precision, so a round trip is exact)."""
    path = Path(path)
    cols = {"t": arrays["t"]}
    for key, names in columns(vehicle).items():
        if arrays[key].shape[1:] != (len(names),):
            raise ValueError(f"{key} has shape {arrays[key].shape}; vehicle {vehicle.name!r} has {len(names)} "
                             f"coordinates {names}")
        for i, n in enumerate(names):
            cols[n] = arrays[key][:, i]
    if "payload_mass" in arrays:
        cols["payload_mass"] = arrays["payload_mass"]
    if "attached" in arrays:
        cols["attached"] = np.asarray(arrays["attached"]).astype(np.float64)
    if include_segment and "segment" in arrays:
        cols["segment"] = np.asarray(arrays["segment"]).astype(np.float64)
    data = np.stack(list(cols.values()), 1)
    with atomic_write(path) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=",".join(cols), comments="", fmt="%.17g")
    return path
