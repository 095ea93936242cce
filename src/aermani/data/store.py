"""The on-disk format of a flight dataset: its schema, verification and atomic, deterministic writes.

One dataset is a directory (schema ``conventions.DATA_SCHEMA`` = "aermani-flight/1")::

    <dir>/
        train.npz               the training flights (one per payload condition), concatenated
        validation.npz          the open-loop validation flight (may hold 0 samples)
        meta.json               see below

Each .npz is an uncompressed zip of .npy members (fixed timestamps, so same arrays -> same bytes),
one member per field, all with the same leading length N (samples at log_hz):

    field           shape    dtype    meaning
    t               (N,)     float64  time since the start of its flight [s]
    chi             (N, D)   float64  *measured* generalized coordinates (sensor noise on); D = 6+n, the vehicle's
    chi_dot         (N, D)   float64  measured generalized velocities (Euler rates)
    tau             (N, D)   float64  command computed at sample j, held until j+1
    H               (N, D)   float64  label tau - Mbar chi_ddot, chi_ddot from chi_dot (labels.py)
    segment         (N,)     int64    contiguous segment id, unique across the file; windows never cross it
    flight          (N,)     int64    flight id (0.. per file)
    payload_mass    (N,)     float64  payload attached at this sample [kg] (0 when none)
    attached        (N,)     bool     payload attached
  optional (analysis only; never a model input; checked when present):
    chi_ddot        (N, D)   float64  the differentiated chi_dot used for H
    chi_true, chi_dot_true (N, D) float64  simulator ground truth (no sensor noise)
    chi_ddot_true   (N, D)   float64  central difference of chi_dot_true (per segment, noise-free)
    H_true          (N, D)   float64  tau - Mbar chi_ddot_true
    chi_d, chi_dot_d, chi_ddot_d (N, D) float64  reference
    condition_mass  (N,)     float64  the flight's payload condition [kg]
    arm_pose_class  (N,)     int64    0 tucked/compact, 1 forward (alpha1 < -15 deg), 2 back (> 15 deg)
    speed_class     (N,)     int64    0 < 0.5 m/s, 1 0.5-1.0 m/s, 2 > 1.0 m/s (reference speed)
    trajectory_family (N,)   int64    0 random sinusoids, 1 lemniscate, 2 hover, -1 unknown/real log
    motor_thrusts   (N, 4)   float64  rotor thrusts [N]
    ee_pos          (N, 3)   float64  end-effector position [m]
    vbat            (N,)     float64  battery voltage [V] (real logs)

meta.json: {"schema", "generator_version", "package_version", "git_commit", "cache_key", "config"
(the full resolved data config, sim parameters included), "rates" {log_hz, control_hz, physics_hz},
"MBAR", "vehicle" (aermani.vehicle.Vehicle.as_dict(): name, joint_names, mbar, actuation; a dataset without it is
the simulated arm's, with its "MBAR"), "seeds", "flights" (per-flight info), "derivative",
"arrays" {split: {field: {shape, dtype}}},
"files" {name: {bytes, members: {field: [start, end) byte range}}}, "created_unix"}.

Writing: everything goes to ``<parent>/.tmp-<name>-<pid>-<rand>/``, each file fsynced, then the
directory is renamed onto ``<parent>/<name>`` (atomic on POSIX). On any error the temp dir is removed;
an existing complete dataset is never overwritten unless ``overwrite=True`` (then swapped in by
rename, the old one removed afterwards). A writer killed outright (SIGKILL) leaves only its
``.tmp-*`` directory, which ``remove_stale_tmp`` drops. Loading verifies every required field, shapes and dtypes
against the schema and meta, finiteness, and zip CRCs; errors name the file and the field. The loaded fields are
read-only memory maps of the stored members (a split may be written as parts, e.g. one per flight, streamed into
one member per field), so a dataset larger than memory trains from its file.
"""

from __future__ import annotations

import json
import mmap
import os
import shutil
import subprocess
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from aermani.atomic_files import atomic_directory, naming_full_disk
from aermani.conventions import DATA_SCHEMA
from aermani.data import config as dcfg
from aermani.errors import UserError
from aermani.vehicle import DEFAULT_VEHICLE, Vehicle, arm_vehicle, vehicle_from_config

SPLITS = ("train", "validation")
D = "D"  # a trailing width of the vehicle's chi_dim (6+n)
# field -> (trailing shape, dtype kind) ; kind: "f" float64, "i" int64, "b" bool
REQUIRED = {
    "t": ((), "f"),
    "chi": ((D,), "f"),
    "chi_dot": ((D,), "f"),
    "tau": ((D,), "f"),
    "H": ((D,), "f"),
    "segment": ((), "i"),
    "flight": ((), "i"),
    "payload_mass": ((), "f"),
    "attached": ((), "b"),
}
OPTIONAL = {
    "chi_ddot": ((D,), "f"),
    "chi_true": ((D,), "f"),
    "chi_dot_true": ((D,), "f"),
    "chi_ddot_true": ((D,), "f"),
    "H_true": ((D,), "f"),
    "chi_d": ((D,), "f"),
    "chi_dot_d": ((D,), "f"),
    "chi_ddot_d": ((D,), "f"),
    "condition_mass": ((), "f"),
    "arm_pose_class": ((), "i"),
    "speed_class": ((), "i"),
    "trajectory_family": ((), "i"),
    "motor_thrusts": ((4,), "f"),
    "ee_pos": ((3,), "f"),
    "vbat": ((), "f"),
}
SCHEMA_FIELDS = {**REQUIRED, **OPTIONAL}
_DTYPES = {"f": np.float64, "i": np.int64, "b": np.bool_}


class DatasetError(UserError):
    """A dataset file is missing, truncated, or violates the schema."""


@dataclass
class FlightDataset:
    train: dict
    validation: dict
    meta: dict
    path: Path | None = None
    extra: dict = field(default_factory=dict)

    @property
    def vehicle(self) -> Vehicle:
        return dataset_vehicle(self.meta)


def dataset_vehicle(meta: dict, where: str = "meta.json") -> Vehicle:
    """The vehicle a dataset's meta records; one written before vehicles were recorded is the simulated arm's, with
    the Mbar its "MBAR" field holds."""
    if meta.get("vehicle") is not None:
        return vehicle_from_config(meta["vehicle"], where=f"{where}: field 'vehicle'")
    arm = arm_vehicle()
    return Vehicle(DEFAULT_VEHICLE, arm.joint_names, tuple(meta.get("MBAR") or arm.mbar), arm.actuation)


# ----------------------------------------------------------------------------------- arrays --
def content_key(ds: FlightDataset) -> str:
    """16 hex chars of sha256 over every array of both splits (name, dtype, shape, bytes): which data a run was
    trained on, whatever source and config produced it (a checkpoint records it; a resume on other data is refused)."""
    import hashlib

    h = hashlib.sha256()
    for split, arrays in (("train", ds.train), ("validation", ds.validation)):
        for k in sorted(arrays):
            a = np.ascontiguousarray(arrays[k])
            h.update(f"{split}/{k}|{a.dtype.str}|{a.shape}\n".encode())
            h.update(a.data)
            release_pages(arrays[k])
    return h.hexdigest()[:16]


def release_pages(a) -> None:
    """Drop a memory-mapped array's pages from this process's resident set (the page cache keeps them; the next read
    faults them back in), so one pass over a loaded dataset holds one field at a time, not the whole file. Arrays in
    memory are left alone."""
    while a is not None:  # a view of a memory map (np.asarray of one) reaches the mmap through its bases
        if isinstance(a, mmap.mmap):
            if hasattr(a, "madvise"):
                a.madvise(mmap.MADV_DONTNEED)
            return
        a = getattr(a, "base", None)


# Rows per block when a pass over a (memory-mapped) field goes block by block.
BLOCK_ROWS = 1 << 20


def _all_finite(a: np.ndarray) -> int | None:
    """None when every value of float array ``a`` (n, ...) is finite, else the first bad row; block by block, so a
    memory-mapped field is read once and its pages released."""
    n = len(a)
    flat = a.reshape(n, -1) if n else a.reshape(0, 0)  # an empty split has no bad row (and -1 is undefined at 0 rows)
    for lo in range(0, n, BLOCK_ROWS):
        ok = np.isfinite(flat[lo:lo + BLOCK_ROWS]).all(1)
        if not ok.all():
            return lo + int(np.flatnonzero(~ok)[0])
    release_pages(a)
    return None


def coerce(arrays: dict, where: str = "arrays") -> dict:
    """Cast schema fields to their on-disk dtypes; drop None; refuse non-schema fields."""
    out = {}
    for k, v in arrays.items():
        if v is None:
            continue
        if k not in SCHEMA_FIELDS:
            raise DatasetError(f"{where}: field {k!r} is not in schema {DATA_SCHEMA}; allowed: {sorted(SCHEMA_FIELDS)}")
        out[k] = np.ascontiguousarray(np.asarray(v).astype(_DTYPES[SCHEMA_FIELDS[k][1]], copy=False))
    return out


def verify_arrays(arrays: dict, where: str, vehicle: Vehicle, expected: dict | None = None) -> None:
    """Schema check: required fields, shapes consistent (the widths of ``vehicle``), dtypes, finite values."""
    for k in REQUIRED:
        if k not in arrays:
            raise DatasetError(f"{where}: required field {k!r} missing")
    n = len(arrays["t"])
    for k, a in arrays.items():
        if k not in SCHEMA_FIELDS:
            raise DatasetError(f"{where}: field {k!r} is not in schema {DATA_SCHEMA}")
        trail, kind = SCHEMA_FIELDS[k]
        shape = (n, *(vehicle.chi_dim if w == D else w for w in trail))
        if a.shape != shape:
            names = f" (vehicle {vehicle.name!r}: chi = {', '.join(vehicle.chi_names)})" if D in trail else ""
            raise DatasetError(f"{where}: field {k!r} has shape {a.shape}, expected {shape}{names}")
        if a.dtype != _DTYPES[kind]:
            raise DatasetError(f"{where}: field {k!r} has dtype {a.dtype}, expected {np.dtype(_DTYPES[kind])}")
        bad = _all_finite(a) if kind == "f" else None
        if bad is not None:
            raise DatasetError(f"{where}: field {k!r} holds non-finite values (first at sample {bad})")
        if expected is not None and k in expected:
            e = expected[k]
            if list(a.shape) != list(e["shape"]) or str(a.dtype) != e["dtype"]:
                raise DatasetError(f"{where}: field {k!r} is {a.shape} {a.dtype}, "
                                   f"meta.json says {e['shape']} {e['dtype']}")
    if expected is not None:
        for k in expected:
            if k not in arrays:
                raise DatasetError(f"{where}: field {k!r} listed in meta.json is missing")
    if n and np.any(np.diff(arrays["segment"]) < 0):
        raise DatasetError(f"{where}: field 'segment' must be non-decreasing (contiguous segment ids)")


def _write_npz(path: Path, parts: dict | list[dict]) -> dict:
    """Deterministic uncompressed npz, one member per field holding the parts' arrays of that field concatenated in
    order (one part: the bytes numpy's own writer gives); returns {"bytes", "members": {field: [start, end)}}."""
    parts = [parts] if isinstance(parts, dict) else parts
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for k in sorted(parts[0]):
            info = zipfile.ZipInfo(f"{k}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_STORED
            with zf.open(info, "w", force_zip64=True) as f:
                _write_concatenated(f, [p[k] for p in parts])
    with open(path, "rb+") as f:
        os.fsync(f.fileno())
    with zipfile.ZipFile(path) as zf:
        infos = sorted(zf.infolist(), key=lambda i: i.header_offset)
        ends = [i.header_offset for i in infos[1:]] + [zf.start_dir]
        members = {i.filename[:-4]: [i.header_offset, e] for i, e in zip(infos, ends)}
    return {"bytes": path.stat().st_size, "members": members}


def _write_concatenated(f, pieces: list[np.ndarray]) -> None:
    """One .npy stream of the pieces stacked along their first axis, written block by block (a memory-mapped piece
    never sits in memory whole)."""
    header = np.lib.format.header_data_from_array_1_0(pieces[0])
    header["shape"] = (sum(len(p) for p in pieces), *pieces[0].shape[1:])
    np.lib.format.write_array_header_1_0(f, header)  # the header np.save writes for these shapes
    for p in pieces:
        for lo in range(0, len(p), BLOCK_ROWS):
            f.write(np.ascontiguousarray(p[lo:lo + BLOCK_ROWS]).tobytes())
        release_pages(p)


def _read_npz(path: Path, file_meta: dict | None) -> dict:
    """The npz's fields as read-only memory maps of its stored members (each read through once, which checks its
    CRC); a compressed member (never written here) is read into memory."""
    if not path.is_file():
        raise DatasetError(f"{path}: file missing")
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as e:
        size = path.stat().st_size
        msg = f"{path}: not a readable npz archive ({e})"
        if file_meta and size < file_meta["bytes"]:
            hit = [k for k, (s, t) in sorted(file_meta["members"].items(), key=lambda kv: kv[1][0]) if t > size]
            where = f"; field {hit[0]!r} is cut off" if hit else ""
            msg = f"{path}: truncated ({size} of {file_meta['bytes']} bytes){where}"
        raise DatasetError(msg) from None
    out = {}
    with zf:
        for info in zf.infolist():
            k = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
            try:
                if info.compress_type == zipfile.ZIP_STORED:
                    out[k] = _mapped_member(path, zf, info)
                else:
                    with zf.open(info) as f:
                        out[k] = np.lib.format.read_array(f, allow_pickle=False)
            except Exception as e:  # CRC error, short member, bad header
                raise DatasetError(f"{path}: field {k!r} unreadable ({type(e).__name__}: {e})") from None
    return out


def _mapped_member(path: Path, zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    """A stored .npy member as a read-only np.memmap at its place in the file, after one streamed read of the member
    (zipfile checks the CRC at its end; the length is checked against the header)."""
    with zf.open(info) as f:
        version = np.lib.format.read_magic(f)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, fortran, dtype = read_header(f)
        if dtype.hasobject:
            raise ValueError("object arrays are not allowed")
        head = f.tell()
        want = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        got = 0
        while chunk := f.read(1 << 24):
            got += len(chunk)
    if got != want:
        raise ValueError(f"{got} data bytes, the header's shape {shape} needs {want}")
    if want == 0:
        return np.zeros(shape, dtype)
    with open(path, "rb") as fh:
        fh.seek(info.header_offset)
        local = fh.read(30)
    if local[:4] != b"PK\x03\x04":
        raise ValueError("bad local file header")
    name_len, extra_len = int.from_bytes(local[26:28], "little"), int.from_bytes(local[28:30], "little")
    start = info.header_offset + 30 + name_len + extra_len + head
    return np.memmap(path, dtype=dtype, mode="r", offset=start, shape=shape, order="F" if fortran else "C")


# -------------------------------------------------------------------------------- metadata --
def _git_commit() -> str | None:
    root = dcfg.project_root()
    if root is None or not (root / ".git").exists():
        return None
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5)
        return sha.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "") if sha.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version("aermani")
    except Exception:  # pragma: no cover
        return "unknown"


def base_meta(c: dict) -> dict:
    vehicle = vehicle_from_config(c.get("vehicle"), "data.vehicle")
    return {
        "schema": DATA_SCHEMA,
        "generator_version": dcfg.GENERATOR_VERSION,
        "package_version": _package_version(),
        "git_commit": _git_commit(),
        "cache_key": dcfg.cache_key(c),
        "config": c,
        "rates": {k: float(c[k]) for k in ("log_hz", "control_hz", "physics_hz")},
        "MBAR": list(vehicle.mbar),
        "vehicle": vehicle.as_dict(),
        "derivative": c["derivative"],
        "created_unix": time.time(),
    }


# ------------------------------------------------------------------------------ write/read --
def write_dataset(path, train: dict | list, validation: dict | list, meta: dict, overwrite: bool = False) -> Path:
    """Atomically write a dataset directory (see module docstring). Returns the final path. A split is a dict of
    arrays or a list of such parts (one per flight), concatenated in order as they are written."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} already holds a dataset; pass overwrite=True to replace it")
    kept = f"the dataset at {path} is {'unchanged' if path.exists() else 'not written'}"
    with atomic_directory(path, _tmp_prefix(path)) as tmp:
        meta = dict(meta)
        meta["arrays"], meta["files"] = {}, {}
        vehicle = dataset_vehicle(meta)
        for split, arrays in (("train", train), ("validation", validation)):
            parts = _checked_parts(arrays, f"{split}.npz", vehicle)
            with naming_full_disk(path / f"{split}.npz", kept):
                meta["files"][f"{split}.npz"] = _write_npz(tmp / f"{split}.npz", parts)
            n = sum(len(p["t"]) for p in parts)
            meta["arrays"][split] = {k: {"shape": [n, *a.shape[1:]], "dtype": str(a.dtype)}
                                     for k, a in parts[0].items()}
        with naming_full_disk(path / "meta.json", kept), open(tmp / "meta.json", "w") as f:
            json.dump(meta, f, indent=1, sort_keys=True, default=_json_default)
    return path


def _checked_parts(arrays, where: str, vehicle: Vehicle) -> list[dict]:
    """A split given whole (one dict) or as parts to concatenate in order (a list of dicts, e.g. one per flight,
    possibly memory-mapped): each coerced and verified, one field set, segment ids non-decreasing across parts."""
    parts = [coerce(p, where) for p in ([arrays] if isinstance(arrays, dict) else list(arrays))]
    if not parts:
        raise DatasetError(f"{where}: no arrays given")
    last = None
    for i, p in enumerate(parts):
        verify_arrays(p, where, vehicle)
        if set(p) != set(parts[0]):
            raise DatasetError(f"{where}: part {i} holds fields {sorted(p)}, part 0 {sorted(parts[0])}")
        if len(p["segment"]):
            if last is not None and p["segment"][0] < last:
                raise DatasetError(f"{where}: field 'segment' must be non-decreasing (contiguous segment ids)")
            last = p["segment"][-1]
    return parts


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def load_dataset(path) -> FlightDataset:
    """Load and verify a dataset directory; raises DatasetError naming the file and field."""
    path = Path(path)
    mpath = path / "meta.json"
    if not mpath.is_file():
        raise DatasetError(f"{mpath}: file missing (not a dataset directory)")
    try:
        meta = json.loads(mpath.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"{mpath}: unreadable JSON ({e})") from None
    if meta.get("schema") != DATA_SCHEMA:
        raise DatasetError(f"{mpath}: field 'schema' is {meta.get('schema')!r}, expected {DATA_SCHEMA!r}")
    try:
        vehicle = dataset_vehicle(meta, str(mpath))
    except ValueError as e:
        raise DatasetError(str(e)) from None
    splits = {}
    for split in SPLITS:
        fname = f"{split}.npz"
        arrays = _read_npz(path / fname, meta.get("files", {}).get(fname))
        verify_arrays(arrays, str(path / fname), vehicle, meta.get("arrays", {}).get(split))
        splits[split] = arrays
    return FlightDataset(splits["train"], splits["validation"], meta, path)


def _tmp_prefix(path: Path) -> str:
    """Name start of write_dataset's temp dirs for `path` (the writer's pid follows it)."""
    return f".tmp-{path.name}-"


def remove_stale_tmp(path) -> None:
    """Drop temp dirs of the dataset at `path` left by a killed writer (its pid no longer exists)."""
    path = Path(path)
    if not path.parent.is_dir():
        return
    for p in path.parent.glob(f"{_tmp_prefix(path)}*"):
        try:
            pid = int(p.name[len(_tmp_prefix(path)):].split("-")[0])
            os.kill(pid, 0)  # raises if no such process
        except ProcessLookupError:
            shutil.rmtree(p, ignore_errors=True)
        except (ValueError, IndexError, PermissionError, OSError):
            continue
