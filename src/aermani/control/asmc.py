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
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

import numpy as np

from aermani.conventions import CHI_DIM, MBAR

ROBUST_MODES = ("paper", "per_row", "scaled")
RATE_MODES = ("fd", "zero")
_YAW = 5


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@dataclass
class ASMCConfig:
    phi: list = field(default_factory=lambda: [1.0, 1.0, 1.5, 1.1, 1.1, 1.0, 1.2, 1.2])
    lam: list = field(default_factory=lambda: [2.0, 2.0, 3.5, 1.5, 1.5, 1.2, 3.0, 3.0])
    mbar: list = field(default_factory=lambda: MBAR.tolist())
    sigma0: float = 0.1
    nu: float = 2.0
    varpi: float = 0.1
    robust: str = "per_row"
    control_hz: float = 50.0
    attitude_rates: str = "fd"  # desired roll/pitch rate: filtered finite difference or zero
    attitude_accels: str = "zero"  # desired roll/pitch acceleration: fd of the filtered rate, or zero
    rate_filter_hz: float = 8.0  # first-order low-pass on the finite-difference rates
    max_tilt_deg: float = 35.0  # clamp on the desired roll/pitch (keeps the attitude reference sane)

    def __post_init__(self):
        for name in ("phi", "lam", "mbar"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (CHI_DIM,) or not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise ValueError(f"controller.{name} must be 8 positive numbers, got {getattr(self, name)}")
            setattr(self, name, v.tolist())
        if self.robust not in ROBUST_MODES:
            raise ValueError(f"controller.robust={self.robust!r}; allowed: {ROBUST_MODES}")
        for name in ("attitude_rates", "attitude_accels"):
            if getattr(self, name) not in RATE_MODES:
                raise ValueError(f"controller.{name}={getattr(self, name)!r}; allowed: {RATE_MODES}")
        for name in ("sigma0", "nu", "varpi", "control_hz", "rate_filter_hz", "max_tilt_deg"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"controller.{name} must be > 0, got {getattr(self, name)}")

    @classmethod
    def from_dict(cls, d: dict | None) -> "ASMCConfig":
        d = dict(d or {})
        d.pop("name", None)
        d.pop("_target_", None)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown controller keys {unknown}; allowed: {sorted(known)}")
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


class AdaptiveSlidingModeController:
    """Stateful controller; call ``command`` once per control step (dt = 1 / control_hz, ZOH outside)."""

    def __init__(self, config: ASMCConfig | dict | None = None):
        self.cfg = config if isinstance(config, ASMCConfig) else ASMCConfig.from_dict(config)
        self.phi = np.asarray(self.cfg.phi)
        self.lam = np.asarray(self.cfg.lam)
        self.mbar = np.asarray(self.cfg.mbar)
        self.dt = 1.0 / self.cfg.control_hz
        self.row_scale = self.mbar / self.mbar[0]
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
        self.last_chi_d = np.zeros(CHI_DIM)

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

    def command(self, chi, chi_dot, chi_d, chi_dot_d, chi_ddot_d, h_hat=None) -> np.ndarray:
        """One control step. chi_d rows 3, 4 (roll, pitch) are ignored: they come from the force.
        h_hat: (8,) residual estimate in physical units (None = 0). Returns tau (8,)."""
        chi = np.asarray(chi, float)
        chi_dot = np.asarray(chi_dot, float)
        chi_d = np.array(chi_d, float)
        chi_dot_d = np.array(chi_dot_d, float)
        chi_ddot_d = np.array(chi_ddot_d, float)
        h = np.zeros(CHI_DIM) if h_hat is None else np.asarray(h_hat, float)
        if h.shape != (CHI_DIM,):
            raise ValueError(f"h_hat must have shape (8,), got {h.shape}")
        lam, phi, mbar = self.lam, self.phi, self.mbar

        # Position rows -> desired world force (nominal part, before the robust term).
        p = slice(0, 3)
        e_p = chi[p] - chi_d[p]
        ed_p = chi_dot[p] - chi_dot_d[p]
        s_p = ed_p + phi[p] * e_p
        force = -lam[p] * s_p + mbar[p] * (chi_ddot_d[p] - phi[p] * ed_p) + h[p]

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
        tau = -lam * s + mbar * (chi_ddot_d - phi * e_dot) + h
        tau -= self._robust(s)
        self.last_s = s
        self.last_chi_d = chi_d
        return tau

    def joint_rows(self, chi, chi_dot, chi_d, chi_dot_d, chi_ddot_d, h_hat=None) -> np.ndarray:
        """Rows 6, 7 (the arm) of eq. (10) alone, for a servo-rate joint loop between control steps: same law,
        current sigma_hat (adapted only at the control steps). Returns the two joint torques."""
        j = slice(6, 8)
        e = np.asarray(chi, float)[j] - np.asarray(chi_d, float)[j]
        e_dot = np.asarray(chi_dot, float)[j] - np.asarray(chi_dot_d, float)[j]
        s = e_dot + self.phi[j] * e
        h = np.zeros(2) if h_hat is None else np.asarray(h_hat, float)[j]
        tau = -self.lam[j] * s + self.mbar[j] * (np.asarray(chi_ddot_d, float)[j] - self.phi[j] * e_dot) + h
        s_full = self.last_s.copy()
        s_full[j] = s
        if self.cfg.robust == "per_row":
            return tau - self.sigma_hat[j] * s / np.sqrt(s * s + self.cfg.varpi)
        term = self.sigma_hat[0] * s / np.sqrt(float(s_full @ s_full) + self.cfg.varpi)
        return tau - (term * self.row_scale[j] if self.cfg.robust == "scaled" else term)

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
