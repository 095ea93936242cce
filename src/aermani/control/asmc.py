"""Adaptive sliding-mode controller of the paper, eq. (10), Table III gains.

    e = chi - chi_d,   s = e_dot + Phi e
    tau = -Lambda s + Mbar (chi_ddot_d - Phi e_dot) + H_hat - sigma_hat s / sqrt(|s|^2 + varpi)
    sigma_hat_dot = |s| - nu sigma_hat                      (explicit Euler at the control dt)

Only x, y, z, yaw and the joints are commanded from outside. The position rows give the desired world
force F; the desired roll and pitch follow from its direction and the desired yaw (Z-Y-X,
``attitude.desired_roll_pitch``) and become the attitude rows' chi_d. Their rates come from a
low-pass-filtered finite difference across control steps (``attitude_rates: fd``) or are taken as zero
(``zero``); their second derivative is the finite difference of the filtered rate (``fd``) or zero.
The desired tilt is taken from F *before* the robust term, so that the 8-D s exists in one pass; the robust
term still enters the applied force (its thrust projection).

Robust term options (``robust``):
  "paper"   : one scalar sigma_hat driven by the 8-D |s| and applied to all rows, exactly eq. (10).
  "per_row" : one sigma_hat_i per row, sigma_hat_i_dot = |s_i| - nu sigma_hat_i, term_i = sigma_hat_i s_i /
              sqrt(s_i^2 + varpi)  (eq. 10 applied row by row).
  "scaled"  : the paper's scalar sigma_hat, with row i of the term scaled by Mbar_ii / Mbar_11, so the light
              attitude and arm rows see a robust gain in proportion to their inertia.
The default is chosen by measurement on the mission (see conf/controller/asmc.yaml and the README).

Gain units (``gain_units``). The paper flies PX4, whose moment/thrust commands are normalized (1 = full scale), so
Table III's Lambda and sigma0 are read as normalized: "normalized" multiplies row i of Lambda and of the robust term
by the SI value of one unit for its row group, ``full_scale`` = [position N, roll/pitch N m, yaw N m, joint N m].
Roll/pitch/yaw use the mixer's physical limits (2 d f_max = 8.27 N m, 2 kQ/kT f_max = 0.971 N m, see
``actuator_full_scale``); position and joint are chosen by measurement (5 N, 1 N m): the physical 72 N makes the
position loop far faster than the tilt loop can follow (its dominant pole is -Phi = -1.1 /s whatever Lambda), and
3 N m puts the 400 Hz arm loop at dt Kd / J_min ~ 1.9. Phi (1/s) and Mbar (defines H) stay as Table III. "si" uses
Table III as-is in SI (paper-literal; measured: the payload's pitch moment and weight sag the stiffness-1.65 N m/rad
pitch row and 5.25 N/m z row until the mission fails). The same controller serves every method.
The attitude rows can also be re-evaluated between control steps (``attitude_rows``; closed_loop.attitude_hz) with
the desired tilt, its rates, H_hat and sigma_hat held from the last control step.

Control-affine residual (``command(..., h_slope=B)``): h_hat is then the intercept a of
H_hat = a + B tau_t and the command solves (I - B) tau = v + a (control/affine_command.py), v the law without H_hat;
the desired tilt is taken from the force with H_hat at the previous control step's command, a + B tau_(t-1)
(``last_tau``; the inner loops' later changes to rows 3-7 are not in it), which is also the
fallback where I - B is ill-conditioned (cond > ``affine_cond_max``; counted in ``affine_fallbacks``).
``last_h_hat`` is the H_hat the command holds (the inner loops hold it).

Integral action (``integral: true``, the controller-alone baseline that also removes static bias): tau gains
-Lambda Ki int(s) dt. Since int(s) = e + Phi int(e), a constant disturbance d is held at s = 0, e = 0 (without it
the law settles at Lambda s = d, e = d / (Lambda Phi): ~0.11 m of z sag under 300 g). The integral is clamped per
row to integral_limit normalized units (anti-windup) and held by the inner loops between control steps.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from aermani.conventions import dataclass_from_dict
from aermani.vehicle import arm_vehicle

# This module serves the simulated arm only (it flies that vehicle): its widths and Mbar are that vehicle's.
CHI_DIM = arm_vehicle().chi_dim
MBAR = arm_vehicle().mbar_array

ROBUST_MODES = ("paper", "per_row", "scaled")
GAIN_UNITS = ("normalized", "si")
RATE_MODES = ("fd", "zero")
_YAW = 5


def actuator_full_scale(sim_params=None) -> np.ndarray:
    """The vehicle's physical actuator limits per row group, [position N, roll/pitch N m, yaw N m, joint N m]:
    max total thrust 4 f_max; the largest roll/pitch moment the X mixer makes at half thrust (two rotors at f_max,
    two at 0, lever d = arm_length/sqrt 2): 2 d f_max; the largest yaw moment likewise 2 (kQ/kT) f_max; the servo
    torque limit. These are what 1 means in PX4's normalized actuator-control units."""
    from aermani.sim.params import SimParams

    p = sim_params if isinstance(sim_params, SimParams) else SimParams.from_dict(sim_params)
    fmax, d = p.vehicle.max_motor_thrust, p.vehicle.arm_length / np.sqrt(2.0)
    return np.array([4 * fmax, 2 * d * fmax, 2 * p.vehicle.yaw_torque_coeff * fmax, p.arm.torque_limit])


def row_units(cfg: "ASMCConfig", sim_params=None) -> np.ndarray:
    """(8,) SI value of one normalized unit per row (ones for gain_units=si)."""
    if cfg.gain_units == "si":
        return np.ones(CHI_DIM)
    g = np.asarray(cfg.full_scale, float) if cfg.full_scale is not None else actuator_full_scale(sim_params)
    return np.array([g[0]] * 3 + [g[1]] * 2 + [g[2]] + [g[3]] * 2)


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@dataclass
class ASMCConfig:
    """The controller group's schema (conf/controller): eq. (10) with the paper's Table III gains. Why the
    gain units, the full scale, the robust term and the rate filter are what they are: docs/decisions.md."""

    phi: list = field(default_factory=lambda: [1.0, 1.0, 1.5, 1.1, 1.1, 1.0, 1.2, 1.2])
    lam: list = field(default_factory=lambda: [2.0, 2.0, 3.5, 1.5, 1.5, 1.2, 3.0, 3.0])
    mbar: list = field(default_factory=lambda: MBAR.tolist())
    sigma0: float = 0.1
    nu: float = 2.0
    varpi: float = 0.1
    robust: str = "paper"  # paper (eq. 10 exactly) | per_row | scaled (module docstring)
    # normalized: Lambda and sigma0 in normalized actuator units (1 = full scale) times full_scale; si: Table III
    # as SI numbers (paper-literal; it fails the mission)
    gain_units: str = "normalized"
    # SI per normalized unit [position N, roll/pitch N m, yaw N m, joint N m] for gain_units=normalized: roll,
    # pitch, yaw the mixer's physical limits, position and joint chosen on the mission; null: the vehicle's
    # physical actuator limits (actuator_full_scale(SimParams)).
    full_scale: list | None = field(default_factory=lambda: [5.0, 8.27, 0.971, 1.0])
    control_hz: float = 50.0
    attitude_rates: str = "fd"  # desired roll/pitch rate: low-pass finite difference (fd) or zero
    attitude_accels: str = "fd"  # desired roll/pitch acceleration: fd of the filtered rate, or zero
    rate_filter_hz: float = 2.0  # first-order low-pass on the fd tilt rates (a much wider filter fails flights)
    max_tilt_deg: float = 35.0  # clamp on the desired roll/pitch (keeps the attitude reference sane)
    # Integral action (the controller-alone row that also removes static bias, conf/controller/asmc_integral.yaml):
    # tau gains -Lambda Ki int(s) dt per row, its magnitude clamped to integral_limit normalized (full-scale) units
    # per row (anti-windup).
    integral: bool = False
    ki: list = field(default_factory=lambda: [0.5] * CHI_DIM)  # [1/s] per row; 0 leaves a row without integral action
    integral_limit: float = 2.0
    # a control-affine residual's solve (I - B) tau = v + a is refused above this 2-norm condition number of I - B,
    # and the command falls back to H_hat at the previous command (module docstring)
    affine_cond_max: float = 1e3

    def __post_init__(self):
        for name in ("phi", "lam", "mbar"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (CHI_DIM,) or not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise ValueError(f"controller.{name} must be 8 positive numbers, got {getattr(self, name)}")
            setattr(self, name, v.tolist())
        if self.gain_units not in GAIN_UNITS:
            raise ValueError(f"controller.gain_units={self.gain_units!r}; allowed: {GAIN_UNITS}")
        if self.full_scale is not None:
            v = np.asarray(self.full_scale, dtype=float)
            if v.shape != (4,) or not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise ValueError(f"controller.full_scale must be null or 4 positive numbers "
                                 f"[position N, roll/pitch N m, yaw N m, joint N m], got {self.full_scale}")
            self.full_scale = v.tolist()
        if self.robust not in ROBUST_MODES:
            raise ValueError(f"controller.robust={self.robust!r}; allowed: {ROBUST_MODES}")
        for name in ("attitude_rates", "attitude_accels"):
            if getattr(self, name) not in RATE_MODES:
                raise ValueError(f"controller.{name}={getattr(self, name)!r}; allowed: {RATE_MODES}")
        ki = np.asarray(self.ki, dtype=float)
        if ki.shape != (CHI_DIM,) or not np.all(np.isfinite(ki)) or np.any(ki < 0):
            raise ValueError(f"controller.ki must be 8 numbers >= 0, got {self.ki}")
        self.ki = ki.tolist()
        for name in ("sigma0", "nu", "varpi", "control_hz", "rate_filter_hz", "max_tilt_deg", "integral_limit",
                     "affine_cond_max"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"controller.{name} must be > 0, got {getattr(self, name)}")

    @classmethod
    def from_dict(cls, d: dict | None) -> "ASMCConfig":
        return dataclass_from_dict(cls, d, "controller", drop=("name", "_target_"))

    def to_dict(self) -> dict:
        return asdict(self)


class AdaptiveSlidingModeController:
    """Stateful controller; call ``command`` once per control step (dt = 1 / control_hz, ZOH outside)."""

    def __init__(self, config: ASMCConfig | dict | None = None, sim_params=None):
        """sim_params: SimParams (or dict) whose actuator limits convert normalized gains (None: the defaults)."""
        self.cfg = config if isinstance(config, ASMCConfig) else ASMCConfig.from_dict(config)
        self.phi = np.asarray(self.cfg.phi)
        self.unit = row_units(self.cfg, sim_params)
        self.lam = np.asarray(self.cfg.lam) * self.unit  # SI
        self.mbar = np.asarray(self.cfg.mbar)
        self.dt = 1.0 / self.cfg.control_hz
        self.row_scale = self.mbar / self.mbar[0]
        self.ki = np.asarray(self.cfg.ki) if self.cfg.integral else np.zeros(CHI_DIM)
        # Clamp on int(s) so that |Lambda Ki int(s)| <= integral_limit full-scale units per row.
        with np.errstate(divide="ignore"):
            self._int_max = np.where(self.ki > 0, self.cfg.integral_limit * self.unit / (self.lam * self.ki), 0.0)
        # Imported here so the module loads without the attitude helper (tests may inject one).
        from aermani.control.attitude import desired_roll_pitch

        self._desired_roll_pitch = desired_roll_pitch
        self.reset()

    def reset(self) -> None:
        n = CHI_DIM if self.cfg.robust == "per_row" else 1
        self.sigma_hat = np.full(n, float(self.cfg.sigma0))
        self._prev_tilt = None
        self._tilt_rate = np.zeros(2)
        self._tilt_acc = np.zeros(2)
        self.last_s = np.zeros(CHI_DIM)
        self.int_s = np.zeros(CHI_DIM)  # integral of s over the control steps (integral action)
        self.last_chi_d = np.zeros(CHI_DIM)
        self.last_chi_dot_d = np.zeros(CHI_DIM)
        self.last_chi_ddot_d = np.zeros(CHI_DIM)
        self.last_tau = np.zeros(CHI_DIM)  # the previous command (a control-affine H_hat's tau_(t-1))
        self.last_h_hat = np.zeros(CHI_DIM)  # the H_hat the last command holds
        self.affine_steps = 0  # control steps with a control-affine H_hat, and those that fell back
        self.affine_fallbacks = 0

    def _tilt_reference(self, tilt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Filtered finite-difference rate and acceleration of the desired roll/pitch."""
        if self._prev_tilt is None:
            self._prev_tilt = tilt.copy()
        raw = (tilt - self._prev_tilt) / self.dt
        self._prev_tilt = tilt.copy()
        a = 1.0 - np.exp(-2 * np.pi * self.cfg.rate_filter_hz * self.dt)
        rate_new = self._tilt_rate + a * (raw - self._tilt_rate)
        acc = (rate_new - self._tilt_rate) / self.dt
        self._tilt_rate = rate_new
        self._tilt_acc = acc
        rate = rate_new if self.cfg.attitude_rates == "fd" else np.zeros(2)
        acc = acc if self.cfg.attitude_accels == "fd" else np.zeros(2)
        return rate, acc

    def command(self, chi, chi_dot, chi_d, chi_dot_d, chi_ddot_d, h_hat=None, h_slope=None) -> np.ndarray:
        """One control step. chi_d rows 3, 4 (roll, pitch) are ignored: they come from the force.
        h_hat: (8,) residual estimate in physical units (None = 0); with h_slope (8, 8) it is the intercept a of
        H_hat = a + B tau (module docstring). Returns tau (8,)."""
        chi = np.asarray(chi, float)
        chi_dot = np.asarray(chi_dot, float)
        chi_d = np.array(chi_d, float)
        chi_dot_d = np.array(chi_dot_d, float)
        chi_ddot_d = np.array(chi_ddot_d, float)
        h = np.zeros(CHI_DIM) if h_hat is None else np.asarray(h_hat, float)
        if h.shape != (CHI_DIM,):
            raise ValueError(f"h_hat must have shape (8,), got {h.shape}")
        lam, phi, mbar = self.lam, self.phi, self.mbar
        h_plain = h  # H_hat for the desired tilt: a control-affine one at the previous command
        if h_slope is not None:
            B = np.asarray(h_slope, float)
            if B.shape != (CHI_DIM, CHI_DIM):
                raise ValueError(f"h_slope must have shape (8, 8), got {B.shape}")
            h_plain = h + B @ self.last_tau

        # Position rows -> desired world force (nominal part, before the robust term).
        p = slice(0, 3)
        e_p = chi[p] - chi_d[p]
        ed_p = chi_dot[p] - chi_dot_d[p]
        s_p = ed_p + phi[p] * e_p
        force = -lam[p] * s_p + mbar[p] * (chi_ddot_d[p] - phi[p] * ed_p) + h_plain[p]

        # Desired tilt from the force direction and the desired yaw.
        # Keep the tilt reference defined when the commanded force points down or vanishes (free fall).
        f_dir = np.array([force[0], force[1], max(force[2], 1e-3)])
        if np.all(np.isfinite(f_dir)):
            tilt = np.array(self._desired_roll_pitch(f_dir, float(chi_d[_YAW])), float)
        else:
            tilt = np.zeros(2)
        lim = np.deg2rad(self.cfg.max_tilt_deg)
        tilt = np.clip(tilt, -lim, lim)
        rate, acc = self._tilt_reference(tilt)
        chi_d[3:5], chi_dot_d[3:5], chi_ddot_d[3:5] = tilt, rate, acc

        e = chi - chi_d
        e[3:6] = _wrap(e[3:6])
        e_dot = chi_dot - chi_dot_d
        s = e_dot + phi * e
        self.int_s = np.clip(self.int_s + self.dt * s, -self._int_max, self._int_max)
        base = -lam * s + mbar * (chi_ddot_d - phi * e_dot)
        robust = self.unit * self._robust(s)
        if h_slope is None:
            tau = base + h - lam * self.ki * self.int_s
            tau -= robust
            self.last_h_hat = h
        else:  # sets last_h_hat to the solved H_hat
            tau = self._affine_command(base - lam * self.ki * self.int_s - robust, h, B, h_plain)
        self.last_tau = tau
        self.last_s = s
        self.last_chi_d = chi_d
        self.last_chi_dot_d = chi_dot_d
        self.last_chi_ddot_d = chi_ddot_d
        return tau

    def _affine_command(self, v, a, B, h_fallback) -> np.ndarray:
        """tau = v + H_hat with H_hat = a + B tau solved in closed form, or H_hat at the previous command."""
        from aermani.control.affine_command import solve_command

        self.affine_steps += 1
        tau = solve_command(v, a, B, self.cfg.affine_cond_max)
        if tau is None:
            self.affine_fallbacks += 1
            tau = v + h_fallback
        self.last_h_hat = tau - v
        return tau

    def attitude_rows(self, chi, chi_dot, h_hat=None) -> np.ndarray:
        """Rows 3-5 (roll, pitch, yaw) of eq. (10) alone, for an inner attitude loop between control steps: the
        references (desired tilt from the last force, its rates, yaw) and sigma_hat are held from the last control
        step, the state is fresh. Returns the three Euler-row torques."""
        return self._rows(slice(3, 6), chi, chi_dot, self.last_chi_d, self.last_chi_dot_d, self.last_chi_ddot_d, h_hat)

    def joint_rows(self, chi, chi_dot, chi_d, chi_dot_d, chi_ddot_d, h_hat=None) -> np.ndarray:
        """Rows 6, 7 (the arm) of eq. (10) alone, for a servo-rate joint loop between control steps: same law,
        current sigma_hat (adapted only at the control steps). Returns the two joint torques."""
        return self._rows(slice(6, 8), chi, chi_dot, chi_d, chi_dot_d, chi_ddot_d, h_hat)

    def _rows(self, j: slice, chi, chi_dot, chi_d, chi_dot_d, chi_ddot_d, h_hat) -> np.ndarray:
        """Eq. (10) on the rows j with a fresh state and sigma_hat held (inner loops between control steps)."""
        e = np.asarray(chi, float)[j] - np.asarray(chi_d, float)[j]
        if j.start == 3:
            e = _wrap(e)
        e_dot = np.asarray(chi_dot, float)[j] - np.asarray(chi_dot_d, float)[j]
        s = e_dot + self.phi[j] * e
        h = np.zeros(j.stop - j.start) if h_hat is None else np.asarray(h_hat, float)[j]
        tau = -self.lam[j] * s + self.mbar[j] * (np.asarray(chi_ddot_d, float)[j] - self.phi[j] * e_dot) + h
        tau = tau - self.lam[j] * self.ki[j] * self.int_s[j]  # the integral held from the last control step
        u = self.unit[j]
        if self.cfg.robust == "per_row":
            return tau - u * self.sigma_hat[j] * s / np.sqrt(s * s + self.cfg.varpi)
        s_full = self.last_s.copy()
        s_full[j] = s
        term = self.sigma_hat[0] * s / np.sqrt(float(s_full @ s_full) + self.cfg.varpi)
        return tau - u * (term * self.row_scale[j] if self.cfg.robust == "scaled" else term)

    def _robust(self, s: np.ndarray) -> np.ndarray:
        """Robust term (subtracted from tau) and the Euler step of the adaptive law."""
        cfg = self.cfg
        if cfg.robust == "per_row":
            term = self.sigma_hat * s / np.sqrt(s * s + cfg.varpi)
            self.sigma_hat = self.sigma_hat + self.dt * (np.abs(s) - cfg.nu * self.sigma_hat)
            return term
        norm = float(np.linalg.norm(s))
        term = self.sigma_hat[0] * s / np.sqrt(norm * norm + cfg.varpi)
        if cfg.robust == "scaled":
            term = term * self.row_scale
        self.sigma_hat = self.sigma_hat + self.dt * (norm - cfg.nu * self.sigma_hat)
        return term
