"""The largest values a flight of this vehicle can physically hold: a logged value beyond them is a corrupt or
mis-scaled log (one 1e30 in a CSV would otherwise train, and score, without a word).

Commands tau and labels H are bounded by what the vehicle's actuators can produce, times MARGIN: for the simulated
arm (a vehicle with no ``actuation``) from the simulator's parameters (data.sim), for a vehicle whose conf/vehicle
file states its rotors (mass, inertia, arm_length, motor_positions, pwm_max, pwm_to_thrust, thrust_to_torque: the
crazyflie) from those. Coordinates and rates are bounded by fixed kinematic limits no aerial manipulator reaches.
docs/failure_modes.md lists the default values.
"""

from __future__ import annotations

import numpy as np

from aermani.vehicle import BASE_DIM, Vehicle

MARGIN = 10.0
POSITION_M = 1e4  # |x|, |y|, |z|: 10 km from the origin
ANGLE_RAD = 1e3  # |roll|, |pitch|, |yaw| and joints (yaw may be unwrapped over many turns)
SPEED_M_S = 100.0  # |x_dot|, |y_dot|, |z_dot|
RATE_RAD_S = 100.0  # Euler-angle and joint rates (16 turns per second)
_ROTOR_KEYS = ("mass", "inertia", "arm_length", "motor_positions", "pwm_max", "pwm_to_thrust", "thrust_to_torque")


def limits(vehicle: Vehicle, sim: dict | None) -> dict:
    """{"chi", "chi_dot"[, "tau", "H"]}: per-component bounds on the absolute value (chi_dim,), and "why" per key.
    tau and H are left out for a vehicle whose actuators are not stated."""
    n = vehicle.chi_dim
    out = {"chi": np.array([POSITION_M] * 3 + [ANGLE_RAD] * (n - 3)),
           "chi_dot": np.array([SPEED_M_S] * 3 + [RATE_RAD_S] * (n - 3)),
           "why": {"chi": "a kinematic limit, data/bounds.py", "chi_dot": "a kinematic limit, data/bounds.py"}}
    peaks = _actuator_peaks(vehicle, sim)
    if peaks is not None:
        tau_peak, accel_peak, source = peaks
        out["tau"] = MARGIN * tau_peak
        out["H"] = out["tau"] + vehicle.mbar_array * MARGIN * accel_peak  # H = tau - Mbar chi_ddot
        out["why"]["tau"] = f"{MARGIN:g} x the actuator limit of {source}"
        out["why"]["H"] = f"{MARGIN:g} x what the actuators of {source} can produce and accelerate"
    return out


def _actuator_peaks(vehicle: Vehicle, sim: dict | None):
    """(peak |tau|, peak |chi_ddot|, where they come from), or None when the vehicle states no actuators."""
    if vehicle.actuation is None and vehicle.n_joints == 2:
        return _simulated_arm(sim)
    a = vehicle.actuation or {}
    if vehicle.n_joints or not all(k in a for k in _ROTOR_KEYS):
        return None
    per_motor = float(np.polyval(list(reversed(a["pwm_to_thrust"])), float(a["pwm_max"])))
    thrust = len(a["motor_positions"]) * per_motor
    yaw = len(a["motor_positions"]) * float(np.polyval(list(reversed(a["thrust_to_torque"])), per_motor))
    tau_peak = np.array([thrust] * 3 + [thrust * float(a["arm_length"])] * 2 + [yaw])
    accel_peak = np.concatenate([[thrust / float(a["mass"]) + 9.81] * 3,
                                 tau_peak[3:] / np.asarray(a["inertia"], dtype=float)])
    return tau_peak, accel_peak, f"vehicle {vehicle.name!r} (conf/vehicle)"


def _simulated_arm(sim: dict | None):
    from aermani.sim.params import SimParams

    p = SimParams.from_dict(sim)
    v, arm = p.vehicle, p.arm
    thrust = 4.0 * v.max_motor_thrust
    tau_peak = np.array([thrust] * 3 + [thrust * v.arm_length] * 2 + [thrust * v.yaw_torque_coeff]
                        + [arm.torque_limit] * 2)
    inertia = np.array(list(v.base_inertia) + [max(x, 1e-3) for x in arm.armature])  # a servo may have none
    accel_peak = np.concatenate([[thrust / p.nominal_total_mass + p.gravity] * 3, tau_peak[BASE_DIM - 3:] / inertia])
    return tau_peak, accel_peak, "the vehicle config data.sim"


def first_violation(values: np.ndarray, bound: np.ndarray) -> tuple[int, int, float] | None:
    """(row, component, value) of the first |value| > bound in an (N, chi_dim) array, row-major; None if none."""
    over = np.abs(values) > bound
    if not over.any():
        return None
    row, comp = np.argwhere(over)[0]
    return int(row), int(comp), float(values[row, comp])
