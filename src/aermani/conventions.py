"""Conventions shared by every stage (docs/design.md §2). Plain Python and numpy only.

chi    (6+n): x, y, z [m] world, z up; roll, pitch, yaw [rad] Z-Y-X Euler; the vehicle's n joint coordinates
              (aermani.vehicle: n = 2 for the simulated arm, alpha1 and alpha2 [rad]; 0 for a bare quadrotor)
chi_dot(6+n): time derivative of chi (Euler-angle rates, not body rates)
tau    (6+n): world force [N] (3), torques conjugate to the Euler angles [N m] (3), joint torques [N m] (n)
zeta   (2(6+n)) : (chi, chi_dot)
frame  (3(6+n)) : what is known at control time j: (zeta_j, tau_{j-1}). A history window is L+1 frames.
H      (6+n): residual H = tau - Mbar chi_ddot (paper eq. 4), Mbar the vehicle's
The widths belong to the vehicle (aermani.vehicle.Vehicle), recorded by every dataset and checkpoint.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

GRAVITY = 9.81

# Data-collection schema tag; a checkpoint records it and refuses data of another schema.
DATA_SCHEMA = "aermani-flight/1"

# A training run folder's artifact: the folder training writes (runtime/pretrained.py), and the torch file runs wrote
# before it (still read).
RUN_ARTIFACT = "predictor"
LEGACY_RUN_ARTIFACT = "predictor.pt"


def run_artifact(run_dir) -> Path:
    """A training run folder's artifact: its predictor/ folder, or the predictor.pt of a run written before it."""
    run_dir = Path(run_dir)
    legacy = run_dir / LEGACY_RUN_ARTIFACT
    return legacy if legacy.is_file() and not (run_dir / RUN_ARTIFACT).exists() else run_dir / RUN_ARTIFACT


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


def to_plain(cfg) -> dict:
    """A config node (OmegaConf DictConfig, resolved) or mapping as a plain dict, a copy; None -> {}. The one
    flattener of config nodes before they reach code that takes plain dicts."""
    if cfg is None:
        return {}
    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)
    import copy

    return copy.deepcopy(dict(cfg))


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
