"""Residual labels H = tau - MBAR * chi_ddot (paper eq. 4).

chi_ddot is not measured: it is differentiated from the *logged* (noisy) chi_dot, per segment, so
no smoothing window ever mixes samples from two segments (a segment boundary may be a gap in a real
log or a restart in a simulated one). Methods (data config ``derivative.method``):

- ``savgol`` (default): Savitzky-Golay derivative, a local least-squares polynomial of degree
  ``order`` over ``window`` samples (odd), differentiated analytically (scipy.signal.savgol_filter,
  deriv=1, mode="interp": the segment ends use the fit of the first/last full window, no padding).
  It is non-causal (uses +-window//2 samples), which is fine for offline labels; window=9, order=3 at
  100 Hz smooths encoder/mocap-rate noise while passing the ~5 Hz content of the flights.
- ``central``: central finite difference (chi_dot[j+1] - chi_dot[j-1]) / (2 dt), one-sided at the
  segment ends (numpy.gradient, edge_order=1). No smoothing: noise is amplified by ~1/(sqrt(2) dt).

A segment shorter than the Savitzky-Golay window falls back to ``central`` for that segment.
"""

from __future__ import annotations

import numpy as np

from aermani.conventions import MBAR

METHODS = ("savgol", "central")


def check_derivative_cfg(method: str, window: int = 9, order: int = 3) -> None:
    if method not in METHODS:
        raise ValueError(f"unknown derivative method {method!r}; allowed: {', '.join(METHODS)}")
    if method == "savgol":
        if int(window) < 3 or int(window) % 2 == 0:
            raise ValueError(f"savgol window must be an odd integer >= 3, got window={window}")
        if not 1 <= int(order) < int(window):
            raise ValueError(f"savgol order must satisfy 1 <= order < window, got order={order}, window={window}")


def segment_bounds(segment: np.ndarray) -> np.ndarray:
    """Start indices of each contiguous run of equal segment ids, plus len(segment) at the end."""
    segment = np.asarray(segment)
    change = np.flatnonzero(segment[1:] != segment[:-1]) + 1
    return np.concatenate([[0], change, [len(segment)]])


def differentiate(x: np.ndarray, segment: np.ndarray, dt: float, method: str = "savgol", window: int = 9, order: int = 3) -> np.ndarray:
    """Time derivative of x (N, D) along axis 0, computed independently inside each segment run."""
    check_derivative_cfg(method, window, order)
    if dt <= 0:
        raise ValueError(f"dt must be positive, got {dt}")
    from scipy.signal import savgol_filter  # slow import (~1-3 s): only where labels are computed

    x = np.asarray(x, dtype=np.float64)
    out = np.empty_like(x)
    b = segment_bounds(segment)
    for s, e in zip(b[:-1], b[1:]):  # one call per segment, vectorized inside
        seg = x[s:e]
        n = e - s
        if n == 1:
            out[s:e] = 0.0
        elif method == "savgol" and n >= int(window):
            out[s:e] = savgol_filter(seg, int(window), int(order), deriv=1, delta=dt, axis=0, mode="interp")
        else:
            out[s:e] = np.gradient(seg, dt, axis=0, edge_order=1)
    return out


def residual_labels(tau: np.ndarray, chi_dot: np.ndarray, segment: np.ndarray, dt: float, method: str = "savgol",
                    window: int = 9, order: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Return (H, chi_ddot_est): H = tau - MBAR * d/dt chi_dot, per segment."""
    chi_ddot = differentiate(chi_dot, segment, dt, method, window, order)
    return np.asarray(tau, dtype=np.float64) - MBAR * chi_ddot, chi_ddot
