"""Simulator parameters: one place for every number of the vehicle, arm, aerodynamics and sensors (docs/design.md §3).

All values SI; angles in rad. SimParams is the schema of the Hydra group conf/sim (aermani.config_schemas): these
defaults are the only place the numbers are written.
Construction validates: negative masses, non-positive rates/lengths or unknown keys raise ValueError.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any

# Max rotor thrust: hover of the 3.0 kg vehicle with a 300 g payload at 45 % of maximum total thrust (paper figure):
# 4 * f_max = 3.3 kg * 9.81 / 0.45  ->  f_max = 17.985 N (about 1.83 kgf, SunnySky V4006 + 14" class).
_F_MAX = round(3.3 * 9.81 / 0.45 / 4.0, 3)


@dataclass
class VehicleParams:
    # Base = frame, battery, electronics, servo brackets. docs/design.md quotes "base about 2.2 kg" and "about 3.0 kg
    # in total"; with the 0.55 kg arm the base gets 2.45 kg so that the whole system weighs the paper's 3.0 kg.
    base_mass: float = 2.45
    base_inertia: tuple = (0.035, 0.035, 0.06)  # diag, about the base COM
    arm_length: float = 0.325  # motor arm (centre to rotor axis), X configuration
    rotor_radius: float = 0.178  # 14-inch propeller
    rotor_height: float = 0.05  # rotor plane above the base COM (ground-effect height)
    yaw_torque_coeff: float = 0.027  # kQ/kT [m]: yaw reaction torque = coeff * thrust
    max_motor_thrust: float = _F_MAX  # [N] per rotor
    motor_time_constant: float = 0.03  # [s] first-order lag of rotor thrust
    gear_height: float = 0.35  # landing-gear feet below the base COM (a tucked arm clears the floor by ~9 cm)


@dataclass
class ArmParams:
    # Joint convention: both joints rotate about body +y. alpha1 = 0: link 1 hangs straight down; alpha = (0, 90 deg)
    # is "tucked" (link 2 horizontal towards body -x). Positive angles swing the chain towards body -x.
    mount_offset: float = 0.08  # joint 1 below the base COM
    link_lengths: tuple = (0.18, 0.18)
    link_masses: tuple = (0.25, 0.2)
    gripper_mass: float = 0.1
    gripper_length: float = 0.05  # link-2 tip to the grasp point (end effector)
    torque_limit: float = 3.0  # [N m] Dynamixel XM430-W210 class stall torque
    # Reflected servo inertia [kg m^2] about each joint axis. Chosen so each joint's total inertia is near the
    # paper's nominal Mbar_alpha = 0.05: a learned residual H = tau - Mbar chi_ddot fed back through tau_{t-1}
    # is only stable when the true inertia exceeds Mbar/2, and Table III's Lambda_alpha = 3 at 50 Hz needs > 0.03.
    armature: tuple = (0.03, 0.045)
    joint_damping: float = 0.02  # [N m s/rad] servo back-EMF, applied as torque (PyBullet damping stays 0)
    joint_limit: float = 2.6  # [rad] symmetric limit on both joints


@dataclass
class AeroParams:
    drag_linear: tuple = (0.30, 0.30, 0.20)  # [N s/m] body axes (rotor/induced drag)
    drag_quadratic: tuple = (0.03, 0.03, 0.12)  # [N s^2/m^2] body axes (form drag)
    # Downwash on the arm: force [N] per metre of horizontal link length per N of rotor thrust, on the rotor axis
    # (~ Cd * link width / disc area, with wake contraction); falls off as a Gaussian of width downwash_width * R.
    downwash_coeff: float = 0.4
    downwash_width: float = 1.0  # Gaussian wake width in rotor radii
    ground_effect_min_ratio: float = 0.5  # clamp height/rotor_radius below this (Cheeseman-Bennett diverges at 0.25)
    wind_mean: tuple = (0.0, 0.0, 0.0)  # [m/s] world
    gust_std: float = 0.5  # [m/s] stationary std of the Ornstein-Uhlenbeck gust per axis
    gust_time_constant: float = 2.0  # [s]


@dataclass
class SensorParams:
    # Motion capture (OptiTrack class) for the base, Dynamixel encoders for the joints.
    position_std: float = 0.001  # [m]
    velocity_std: float = 0.01  # [m/s]
    attitude_std: float = 0.003  # [rad]
    rate_std: float = 0.01  # [rad/s] on Euler-angle rates
    joint_std: float = 0.0015  # [rad] (4096 counts/rev)
    joint_rate_std: float = 0.02  # [rad/s]


@dataclass
class PayloadParams:
    max_mass: float = 0.5  # [kg] attach_payload accepts 0..max_mass
    size: float = 0.04  # [m] cube edge (payload inertia only; no collisions with the robot)


@dataclass
class EffectsParams:
    """Each unmodelled effect switchable by name."""

    drag: bool = True
    downwash: bool = True
    ground_effect: bool = True
    wind: bool = False
    sensor_noise: bool = True
    latency: bool = False


@dataclass
class SimParams:
    physics_hz: float = 400.0  # physics steps per second (log/control rates must divide it)
    gravity: float = 9.81
    solver_iterations: int = 10
    latency_steps: int = 4  # command delay in physics steps when effects.latency is on
    # physics steps between refreshes of the state-dependent aero/servo-damping terms (4 -> 100 Hz at 400 Hz)
    aero_every: int = 4
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    arm: ArmParams = field(default_factory=ArmParams)
    aero: AeroParams = field(default_factory=AeroParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    payload: PayloadParams = field(default_factory=PayloadParams)
    effects: EffectsParams = field(default_factory=EffectsParams)

    def __post_init__(self) -> None:
        _validate(self)

    @property
    def dt(self) -> float:
        return 1.0 / self.physics_hz

    @property
    def nominal_total_mass(self) -> float:
        """Base + arm + gripper, without payload."""
        return self.vehicle.base_mass + sum(self.arm.link_masses) + self.arm.gripper_mass

    def to_dict(self) -> dict:
        return _lists(asdict(self))

    @classmethod
    def from_dict(cls, d: dict | None) -> "SimParams":
        return _build(cls, dict(d or {}), "sim")


def _lists(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _lists(v) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return [_lists(v) for v in x]
    return x


def _build(cls, d: dict, where: str):
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(d) - set(known))
    if unknown:
        raise ValueError(f"unknown {where} parameter(s) {unknown}; allowed: {sorted(known)}")
    kwargs = {}
    for name, value in d.items():
        f = known[name]
        sub = f.default_factory() if callable(f.default_factory) else None
        if is_dataclass(sub):
            if not hasattr(value, "keys"):
                raise ValueError(f"{where}.{name} must be a mapping, got {value!r}")
            kwargs[name] = _build(type(sub), dict(value), f"{where}.{name}")
        elif isinstance(f.default, tuple):
            try:
                kwargs[name] = tuple(float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"{where}.{name} must be a list of numbers, got {value!r}") from None
        else:
            kwargs[name] = value
    return cls(**kwargs)


def _positive(name: str, v: float) -> None:
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {v!r}")


def _nonneg(name: str, v: float) -> None:
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
        raise ValueError(f"{name} must be a non-negative finite number, got {v!r}")


def _vec(name: str, v: tuple, n: int, check) -> None:
    if len(v) != n:
        raise ValueError(f"{name} must have {n} entries, got {v!r}")
    for i, x in enumerate(v):
        check(f"{name}[{i}]", x)


def _validate(p: SimParams) -> None:
    _positive("physics_hz", p.physics_hz)
    _nonneg("gravity", p.gravity)
    if int(p.solver_iterations) != p.solver_iterations or p.solver_iterations < 1:
        raise ValueError(f"solver_iterations must be an integer >= 1, got {p.solver_iterations!r}")
    if int(p.aero_every) != p.aero_every or p.aero_every < 1:
        raise ValueError(f"aero_every must be an integer >= 1, got {p.aero_every!r}")
    if int(p.latency_steps) != p.latency_steps or p.latency_steps < 0:
        raise ValueError(f"latency_steps must be an integer >= 0, got {p.latency_steps!r}")
    v, a, ae, s, pl = p.vehicle, p.arm, p.aero, p.sensors, p.payload
    _positive("vehicle.base_mass", v.base_mass)
    _vec("vehicle.base_inertia", v.base_inertia, 3, _positive)
    i = v.base_inertia
    if i[0] + i[1] < i[2] or i[0] + i[2] < i[1] or i[1] + i[2] < i[0]:
        raise ValueError(f"vehicle.base_inertia {i} violates the triangle inequality of principal inertias")
    for n in ("arm_length", "rotor_radius", "max_motor_thrust", "motor_time_constant", "gear_height"):
        _positive(f"vehicle.{n}", getattr(v, n))
    _nonneg("vehicle.rotor_height", v.rotor_height)
    _nonneg("vehicle.yaw_torque_coeff", v.yaw_torque_coeff)
    _nonneg("arm.mount_offset", a.mount_offset)
    _vec("arm.link_lengths", a.link_lengths, 2, _positive)
    _vec("arm.link_masses", a.link_masses, 2, _positive)
    _vec("arm.armature", a.armature, 2, _nonneg)
    _positive("arm.gripper_mass", a.gripper_mass)
    for n in ("gripper_length", "torque_limit", "joint_limit"):
        _positive(f"arm.{n}", getattr(a, n))
    _nonneg("arm.joint_damping", a.joint_damping)
    _vec("aero.drag_linear", ae.drag_linear, 3, _nonneg)
    _vec("aero.drag_quadratic", ae.drag_quadratic, 3, _nonneg)
    _vec("aero.wind_mean", ae.wind_mean, 3, lambda n, x: _nonneg(n, abs(x)))
    _nonneg("aero.downwash_coeff", ae.downwash_coeff)
    _positive("aero.downwash_width", ae.downwash_width)
    _positive("aero.ground_effect_min_ratio", ae.ground_effect_min_ratio)
    if ae.ground_effect_min_ratio <= 0.25:
        raise ValueError(f"aero.ground_effect_min_ratio must be > 0.25 (model diverges), "
                         f"got {ae.ground_effect_min_ratio}")
    _nonneg("aero.gust_std", ae.gust_std)
    _positive("aero.gust_time_constant", ae.gust_time_constant)
    for f in fields(s):
        _nonneg(f"sensors.{f.name}", getattr(s, f.name))
    _nonneg("payload.max_mass", pl.max_mass)
    _positive("payload.size", pl.size)
    for f in fields(p.effects):
        if not isinstance(getattr(p.effects, f.name), bool):
            raise ValueError(f"effects.{f.name} must be true/false, got {getattr(p.effects, f.name)!r}")
