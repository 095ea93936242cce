"""Conventions shared by every stage (docs/design.md §2). Plain Python and numpy only.

chi    (8)  : x, y, z [m] world, z up; roll, pitch, yaw [rad] Z-Y-X Euler; alpha1, alpha2 [rad]
chi_dot(8)  : time derivative of chi (Euler-angle rates, not body rates)
tau    (8)  : world force [N] (3), torques conjugate to the Euler angles [N m] (3), joint torques [N m] (2)
zeta   (16) : (chi, chi_dot)
frame  (24) : what is known at control time j: (zeta_j, tau_{j-1}). A history window is L+1 frames.
H      (8)  : residual H = tau - MBAR chi_ddot (paper eq. 4)
"""

from __future__ import annotations

import numpy as np

GRAVITY = 9.81
CHI_DIM = 8
ZETA_DIM = 2 * CHI_DIM
TAU_DIM = 8
FRAME_DIM = ZETA_DIM + TAU_DIM
H_DIM = 8

CHI_NAMES = ("x", "y", "z", "roll", "pitch", "yaw", "alpha1", "alpha2")
H_NAMES = tuple(f"H{i + 1}" for i in range(H_DIM))

# Nominal inertia of eq. (4)/(10), paper Table III.
MBAR = np.array([2.0, 2.0, 2.0, 0.02, 0.02, 0.02, 0.05, 0.05])

# Data-collection schema tag; a checkpoint records it and refuses data of another schema.
DATA_SCHEMA = "aermani-flight/1"


def check_rate_divides(fast_hz: float, slow_hz: float, fast_name: str, slow_name: str) -> int:
    """Return fast_hz / slow_hz as an int, or raise one clear error naming both rates."""
    if fast_hz <= 0 or slow_hz <= 0:
        raise ValueError(f"rates must be positive, got {fast_name}={fast_hz} and {slow_name}={slow_hz}")
    ratio = fast_hz / slow_hz
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ValueError(
            f"{fast_name}={fast_hz} Hz must be an integer multiple of {slow_name}={slow_hz} Hz"
        )
    return int(round(ratio))


def euler_rate_matrix(roll: float, pitch: float) -> np.ndarray:
    """W(eta) with omega_body = W(eta) @ eta_dot for Z-Y-X Euler angles eta = (roll, pitch, yaw)."""
    sr, cr = np.sin(roll), np.cos(roll)
    sp, cp = np.sin(pitch), np.cos(pitch)
    return np.array(
        [
            [1.0, 0.0, -sp],
            [0.0, cr, sr * cp],
            [0.0, -sr, cr * cp],
        ]
    )


def dataclass_from_dict(cls, d, where: str, drop: tuple = ()):
    """Build config dataclass ``cls`` from a plain dict, refusing unknown keys with one clear error.
    ``drop`` names keys that config files carry for Hydra only (e.g. "name")."""
    from dataclasses import fields

    d = {k: v for k, v in dict(d or {}).items() if k not in drop}
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"unknown {where} keys {unknown}; allowed: {sorted(known)}")
    return cls(**d)
