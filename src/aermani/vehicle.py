"""The vehicle a dataset, a model and a checkpoint are about (one file per platform in conf/vehicle/).

chi = (x, y, z, roll, pitch, yaw, q_1 .. q_n) in R^(6+n): the base's position and Z-Y-X Euler angles, then the
vehicle's n joint coordinates (revolute: radians). n = 2 for the simulated aerial manipulator (alpha1, alpha2), 0 for
a bare quadrotor. Every width downstream follows from n: chi_dot and tau have 6+n entries, a frame
(chi, chi_dot, tau_prev) 3(6+n), the residual H = tau - Mbar chi_ddot 6+n. Plain Python and numpy only.

``actuation`` is the platform's nominal actuation model as a plain dict, read by the data sources that turn logged
motor commands into tau; its keys are the platform YAML's to document (conf/vehicle/crazyflie.yaml). The simulated
arm has none here: its simulator's actuation is conf/sim.
"""

from __future__ import annotations

import copy
import functools
import math
from dataclasses import dataclass, field

import numpy as np

from aermani.config_files import CONF_DIR
from aermani.conventions import to_plain

BASE_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")
BASE_DIM = len(BASE_NAMES)
ANGLE_SLICE = slice(3, None)  # roll, pitch, yaw and the (revolute) joints: the chi entries in radians
VEHICLE_DIR = CONF_DIR / "vehicle"
DEFAULT_VEHICLE = "arm"  # what a dataset or checkpoint written before vehicles were recorded is about
_KEYS = ("name", "joint_names", "mbar", "actuation")


def h_names(h_dim: int) -> tuple[str, ...]:
    """H1 .. H{h_dim}: the residual's components, named by index (the same for every vehicle)."""
    return tuple(f"H{i + 1}" for i in range(int(h_dim)))


@dataclass(frozen=True, eq=False)
class Vehicle:
    name: str
    joint_names: tuple[str, ...]
    mbar: tuple[float, ...]  # diagonal of the nominal inertia Mbar of H = tau - Mbar chi_ddot (paper eq. 4)
    actuation: dict | None = field(default=None)

    def __post_init__(self):
        where = f"vehicle {self.name!r}"
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"vehicle name must be a non-empty string, got {self.name!r}")
        if isinstance(self.joint_names, str) or not isinstance(self.joint_names, (list, tuple, type(None))):
            raise ValueError(f"{where}: joint_names must be a list of names, got {self.joint_names!r}")
        joints = tuple(self.joint_names or ())
        if not all(isinstance(j, str) and j for j in joints):
            raise ValueError(f"{where}: joint_names must be non-empty strings, got {list(joints)}")
        clash = sorted({j for j in joints if joints.count(j) > 1 or j in BASE_NAMES})
        if clash:
            raise ValueError(f"{where}: joint name(s) {clash} repeat one another or a base coordinate {BASE_NAMES}")
        object.__setattr__(self, "joint_names", joints)
        try:
            mbar = tuple(float(m) for m in self.mbar)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: mbar must be a list of numbers, got {self.mbar!r}") from None
        if len(mbar) != BASE_DIM + len(joints):
            raise ValueError(f"{where}: mbar has {len(mbar)} entries; chi = {list(BASE_NAMES + joints)} needs "
                             f"{BASE_DIM + len(joints)}")
        if not all(math.isfinite(m) and m > 0 for m in mbar):
            raise ValueError(f"{where}: every mbar entry must be a finite number > 0, got {list(mbar)}")
        object.__setattr__(self, "mbar", mbar)
        if self.actuation is not None and not isinstance(self.actuation, dict):
            raise ValueError(f"{where}: actuation must be a mapping or null, got {type(self.actuation).__name__}")
        object.__setattr__(self, "actuation", copy.deepcopy(self.actuation))

    # -- widths ------------------------------------------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def chi_dim(self) -> int:
        return BASE_DIM + self.n_joints

    @property
    def tau_dim(self) -> int:
        return self.chi_dim

    @property
    def h_dim(self) -> int:
        return self.chi_dim

    @property
    def frame_dim(self) -> int:
        """(chi_j, chi_dot_j, tau_{j-1})."""
        return 3 * self.chi_dim

    def window_dims(self) -> dict:
        """The WindowSpec widths of this vehicle's frames and residuals."""
        return {"frame_dim": self.frame_dim, "h_dim": self.h_dim}

    # -- names and arrays --------------------------------------------------------------------------------------------
    @property
    def chi_names(self) -> tuple[str, ...]:
        return BASE_NAMES + self.joint_names

    @property
    def h_names(self) -> tuple[str, ...]:
        return h_names(self.h_dim)

    @property
    def mbar_array(self) -> np.ndarray:
        return np.array(self.mbar, dtype=np.float64)

    # -- plain form (dataset meta, checkpoints, the data config) -----------------------------------------------------
    def as_dict(self) -> dict:
        return {"name": self.name, "joint_names": list(self.joint_names), "mbar": list(self.mbar),
                "actuation": copy.deepcopy(self.actuation)}

    @classmethod
    def from_dict(cls, d: dict, where: str = "vehicle") -> Vehicle:
        if not isinstance(d, dict):
            raise ValueError(f"{where} must be a mapping with keys {list(_KEYS)}, got {type(d).__name__}")
        unknown = sorted(set(d) - set(_KEYS))
        missing = [k for k in ("name", "mbar") if k not in d]
        if unknown or missing:
            what = f"unknown key(s) {unknown}" if unknown else f"missing key(s) {missing}"
            raise ValueError(f"{where}: {what}; allowed: {list(_KEYS)}")
        return cls(d["name"], d.get("joint_names") or (), d["mbar"], d.get("actuation"))

    def __eq__(self, other) -> bool:
        return isinstance(other, Vehicle) and self.as_dict() == other.as_dict()

    def __hash__(self) -> int:
        return hash((self.name, self.joint_names, self.mbar))


def available() -> list[str]:
    """The platforms shipped in conf/vehicle/."""
    return sorted(p.stem for p in VEHICLE_DIR.glob("*.yaml"))


@functools.lru_cache(maxsize=None)
def _load_shipped(name: str) -> Vehicle:
    import yaml

    path = VEHICLE_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown vehicle {name!r}; shipped: {', '.join(available())} (conf/vehicle/)")
    return Vehicle.from_dict(yaml.safe_load(path.read_text()) or {}, where=str(path))


def load_vehicle(name: str) -> Vehicle:
    """A shipped platform by name (conf/vehicle/<name>.yaml)."""
    return _load_shipped(str(name))


def arm_vehicle() -> Vehicle:
    """The simulated aerial manipulator: the vehicle of the simulator and controllers, and of every dataset and
    checkpoint that records none."""
    return load_vehicle(DEFAULT_VEHICLE)


def vehicle_from_config(v, where: str = "vehicle") -> Vehicle:
    """A Vehicle from what a config or a stored file holds: None (the arm), a shipped name, a mapping (the
    conf/vehicle group as composed, or a stored Vehicle.as_dict()), or a Vehicle."""
    if v is None:
        return arm_vehicle()
    if isinstance(v, Vehicle):
        return v
    if isinstance(v, str):
        return load_vehicle(v)
    return Vehicle.from_dict(to_plain(v) if hasattr(v, "keys") else v, where=where)
