"""Residual labels H = tau - Mbar * chi_ddot (paper eq. 4), Mbar the vehicle's (aermani.vehicle).

chi_ddot is not measured: it is differentiated from the *logged* (noisy) chi_dot, per segment, so
no smoothing window ever mixes samples from two segments (a segment boundary may be a gap in a real
log or a restart in a simulated one). Methods (data config ``derivative.method``):

- ``savgol`` (default): Savitzky-Golay derivative, a local least-squares polynomial of degree
  ``order`` over ``window`` samples (odd), differentiated analytically (scipy.signal.savgol_filter,
  deriv=1, mode="interp": the segment ends use the fit of the first/last full window, no padding).
  It is non-causal (uses +-window//2 samples), which is fine for offline labels. Default window=21,
  order=3 at 100 Hz (0.21 s). Measured on a simulated 400 g flight with the default sensor noise
  (velocity std 0.01 m/s), RMS of (H_label - H from savgol of the *true* chi_dot) on H1..H3:
  central 1.40 N, savgol 9/3 0.69 N, 15/3 0.31 N, 21/3 0.19 N, 31/3 0.11 N; order 3 keeps the
  bias on the fast content (payload steps become ~0.2 s ramps) small, lower orders smooth more.
- ``central``: central finite difference (chi_dot[j+1] - chi_dot[j-1]) / (2 dt), one-sided at the
  segment ends (numpy.gradient, edge_order=1). No smoothing: noise is amplified by ~1/(sqrt(2) dt).

A segment shorter than the Savitzky-Golay window falls back to ``central`` for that segment.
"""

from __future__ import annotations

import numpy as np

METHODS = ("savgol", "central")


def check_derivative_cfg(method: str, window: int = 21, order: int = 3) -> None:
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


def _central(x: np.ndarray, bounds: np.ndarray, dt: float) -> np.ndarray:
    out = np.zeros_like(x)
    out[1:-1] = (x[2:] - x[:-2]) / (2 * dt)
    s, e = bounds[:-1], bounds[1:]
    long_ = (e - s) >= 2
    s, e = s[long_], e[long_]
    out[s] = (x[s + 1] - x[s]) / dt  # one-sided at each segment's ends
    out[e - 1] = (x[e - 1] - x[e - 2]) / dt
    single = bounds[:-1][~long_]
    out[single] = 0.0
    return out


def differentiate(x: np.ndarray, segment: np.ndarray, dt: float, method: str = "savgol", window: int = 21,
                  order: int = 3) -> np.ndarray:
    """Time derivative of x (N, D) along axis 0, computed independently inside each segment run."""
    check_derivative_cfg(method, window, order)
    if dt <= 0:
        raise ValueError(f"dt must be positive, got {dt}")
    x = np.asarray(x, dtype=np.float64)
    squeeze = x.ndim == 1
    x = x[:, None] if squeeze else x
    b = segment_bounds(segment)
    out = _central(x, b, dt)  # also the fallback for segments shorter than the window
    if method == "savgol":
        from scipy.signal import savgol_filter  # here: scipy.signal takes seconds to import, config checks need none

        for s, e in zip(b[:-1], b[1:]):
            if e - s >= int(window):
                out[s:e] = savgol_filter(x[s:e], int(window), int(order), deriv=1, delta=dt, axis=0, mode="interp")
    return out[:, 0] if squeeze else out


def residual_labels(tau: np.ndarray, chi_dot: np.ndarray, segment: np.ndarray, dt: float, method: str = "savgol",
                    window: int = 21, order: int = 3, *, mbar) -> tuple[np.ndarray, np.ndarray]:
    """Return (H, chi_ddot_est): H = tau - mbar * d/dt chi_dot, per segment; mbar (D,) the diagonal of Mbar."""
    chi_ddot = differentiate(chi_dot, segment, dt, method, window, order)
    mbar = np.asarray(mbar, dtype=np.float64)
    if mbar.shape != chi_ddot.shape[1:]:
        raise ValueError(f"mbar has shape {mbar.shape}, the velocities {chi_ddot.shape[1:]}: one entry per coordinate")
    return np.asarray(tau, dtype=np.float64) - mbar * chi_ddot, chi_ddot
