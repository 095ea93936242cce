"""The vehicle a dataset, a model and a checkpoint are about (one file per platform in conf/vehicle/).

chi = (x, y, z, roll, pitch, yaw, q_1 .. q_n) in R^(6+n): the base's position and Z-Y-X Euler angles, then the
vehicle's n joint coordinates (revolute: radians). n = 2 for the simulated aerial manipulator (alpha1, alpha2), 0 for
a bare quadrotor. Every width downstream follows from n: chi_dot and tau have 6+n entries, a frame
(chi, chi_dot, tau_prev) 3(6+n), the residual H = tau - Mbar chi_ddot 6+n. Plain Python and numpy (omegaconf for its
MISSING marker only).

A platform's YAML states what its schema, VehicleConfig (registered for the conf/vehicle group by
aermani.config_schemas), does not: the name and Mbar always, the joints and actuation where it has them. Vehicle is
the checked, immutable platform built from those values, the form datasets and checkpoints store.

``actuation`` is the platform's nominal actuation model as a plain dict, read by the data sources that turn logged
motor commands into tau; its keys are the platform YAML's to document (conf/vehicle/crazyflie.yaml). The simulated
arm has none here: its simulator's actuation is conf/sim.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np
from omegaconf import MISSING

from aermani.config_files import CONF_DIR
from aermani.conventions import dataclass_from_dict, to_plain

BASE_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")
BASE_DIM = len(BASE_NAMES)
ANGLE_SLICE = slice(3, None)  # roll, pitch, yaw and the (revolute) joints: the chi entries in radians
VEHICLE_DIR = CONF_DIR / "vehicle"
DEFAULT_VEHICLE = "arm"  # what a dataset or checkpoint written before vehicles were recorded is about


def h_names(h_dim: int) -> tuple[str, ...]:
    """H1 .. H{h_dim}: the residual's components, named by index (the same for every vehicle)."""
    return tuple(f"H{i + 1}" for i in range(int(h_dim)))


@dataclass
class VehicleConfig:
    """The conf/vehicle group's schema: the one home of a platform's defaults. ``name`` and ``mbar`` have none (a
    YAML must state them); Vehicle checks the values (to_object runs the check, as for every schema)."""

    name: str = MISSING
    joint_names: list[str] = field(default_factory=list)  # q_1..q_n, the joints of chi; none for a bare quadrotor
    mbar: list[float] = MISSING  # Mbar's diagonal, one entry per coordinate of chi (Vehicle.mbar)
    # the nominal actuation model (keys: the platform's YAML) that log sources turn motor commands into tau with
    actuation: Optional[dict[str, Any]] = None

    def __post_init__(self) -> None:
        self.to_vehicle()

    def to_vehicle(self) -> Vehicle:
        return Vehicle.from_dict(dataclasses.asdict(self), where=f"vehicle {self.name!r}")


_KEYS = tuple(f.name for f in dataclasses.fields(VehicleConfig))
_REQUIRED = tuple(f.name for f in dataclasses.fields(VehicleConfig) if f.default is MISSING)


def _optional_defaults() -> dict:
    """VehicleConfig's defaults of the keys a platform may leave out."""
    return {f.name: f.default_factory() if f.default_factory is not dataclasses.MISSING else copy.deepcopy(f.default)
            for f in dataclasses.fields(VehicleConfig) if f.name not in _REQUIRED}


@dataclass(frozen=True, eq=False)
class Vehicle:
    name: str
    joint_names: tuple[str, ...]
    mbar: tuple[float, ...]  # diagonal of the nominal inertia Mbar of H = tau - Mbar chi_ddot (paper eq. 4)
    actuation: dict | None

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
        missing = [k for k in _REQUIRED if d.get(k, MISSING) == MISSING]
        if unknown or missing:
            what = f"unknown key(s) {unknown}" if unknown else f"missing key(s) {missing}"
            raise ValueError(f"{where}: {what}; allowed: {list(_KEYS)}")
        full = {**_optional_defaults(), **d}
        return cls(full["name"], full["joint_names"], full["mbar"], full["actuation"])

    def __eq__(self, other) -> bool:
        return isinstance(other, Vehicle) and self.as_dict() == other.as_dict()

    def __hash__(self) -> int:
        return hash((self.name, self.joint_names, self.mbar))


def available() -> list[str]:
    """The platforms shipped in conf/vehicle/."""
    return sorted(p.stem for p in VEHICLE_DIR.glob("*.yaml"))


SCHEMA_DEFAULTS = ["_schema", "_self_"]  # a shipped platform's Hydra defaults: its values over VehicleConfig's


@functools.lru_cache(maxsize=None)
def _load_shipped(name: str) -> Vehicle:
    import yaml

    path = VEHICLE_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown vehicle {name!r}; shipped: {', '.join(available())} (conf/vehicle/)")
    stated = yaml.safe_load(path.read_text()) or {}
    bases = stated.pop("defaults", None)
    if bases != SCHEMA_DEFAULTS:
        raise ValueError(f"{path}: defaults must be {SCHEMA_DEFAULTS} (the schema, then the file), got {bases!r}")
    return dataclass_from_dict(VehicleConfig, stated, str(path)).to_vehicle()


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
