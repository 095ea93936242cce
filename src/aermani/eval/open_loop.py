"""Open-loop scoring of a residual predictor on held-out windows (paper Table I, DESIGN section 8).

The predictor sees physical frames (N, L+1, 24) and returns H_hat_t (N, 8) physical (the first element of its
horizon, the one handed to the controller). RMSE is reported in physical units and normalized by h_std, the
*training-set* standard deviation of H stored in the checkpoint's Normalizer, so the eight components can be
averaged. Probabilistic predictors (with ``sample_batch(frames, n) -> (n, N, 8)``) also get the sample CRPS
(normalized units, mean over components) and the coverage of the 5-95 % sample interval.
Predictions are made in batches of ``batch_size`` windows.
"""

from __future__ import annotations

import numpy as np

from aermani.conventions import H_DIM, H_NAMES
from aermani.eval.metrics import coverage, crps_samples, rmse


def _target(H) -> np.ndarray:
    H = np.asarray(H, float)
    if H.ndim == 3:  # (N, S, 8) horizon targets: score H_t
        H = H[:, 0]
    if H.ndim != 2 or H.shape[1] != H_DIM:
        raise ValueError(f"H must have shape (N, 8) or (N, S, 8), got {H.shape}")
    return H


def _batched(fn, frames, batch_size, axis):
    outs = [np.asarray(fn(frames[i:i + batch_size]), float) for i in range(0, len(frames), batch_size)]
    return np.concatenate(outs, axis=axis)


def run_open_loop(predictor, frames, H, h_std, n_samples: int = 32, batch_size: int = 2048,
                  prefix: str = "open_loop") -> dict:
    """Score ``predictor`` (``.predict_batch(frames) -> (N, 8)``, optional ``.sample_batch(frames, n)``).

    frames: (N, L+1, 24) physical; H: (N, 8) or (N, S, 8) physical; h_std: (8,) training-set std of H.
    Returns flat metrics: {prefix}/rmse_norm, {prefix}/rmse_norm/H1..H8, {prefix}/rmse/H1..H8,
    and {prefix}/crps, {prefix}/coverage90 (and per component) for probabilistic predictors."""
    frames = np.asarray(frames)
    y = _target(H)
    if frames.ndim != 3 or len(frames) != len(y):
        raise ValueError(f"frames must be (N, L+1, 24) with N = {len(y)} windows, got {frames.shape}")
    if len(y) == 0:
        raise ValueError("no windows to score (N = 0)")
    std = np.asarray(h_std, float).reshape(-1)
    if std.shape != (H_DIM,) or np.any(~np.isfinite(std)) or np.any(std <= 0):
        raise ValueError(f"h_std must be 8 positive numbers, got {h_std}")
    pred = _batched(predictor.predict_batch, frames, batch_size, axis=0)
    if pred.shape != y.shape:
        raise ValueError(f"predict_batch returned {pred.shape}, expected {y.shape}")
    r_phys = rmse(pred, y, axis=0)
    r_norm = r_phys / std
    out = {f"{prefix}/rmse_norm": float(np.mean(r_norm)), f"{prefix}/n_windows": int(len(y))}
    for i, name in enumerate(H_NAMES):
        out[f"{prefix}/rmse_norm/{name}"] = float(r_norm[i])
        out[f"{prefix}/rmse/{name}"] = float(r_phys[i])
    if hasattr(predictor, "sample_batch") and getattr(predictor, "probabilistic", True):
        samples = _batched(lambda f: predictor.sample_batch(f, n_samples), frames, batch_size, axis=1)
        if samples.shape != (n_samples, *y.shape):
            raise ValueError(f"sample_batch returned {samples.shape}, expected {(n_samples, *y.shape)}")
        c = crps_samples(samples / std, y / std)
        cov = coverage(samples, y, 0.05, 0.95)
        out[f"{prefix}/crps"] = float(np.mean(c))
        out[f"{prefix}/coverage90"] = float(np.mean(cov))
        for i, name in enumerate(H_NAMES):
            out[f"{prefix}/crps/{name}"] = float(c[i])
            out[f"{prefix}/coverage90/{name}"] = float(cov[i])
    return out


class OraclePredictor:
    """Returns the true H (tests, sanity checks): built with the targets, indexed by call order."""

    probabilistic = False

    def __init__(self, H):
        self._H = _target(H)
        self._i = 0

    def predict_batch(self, frames):
        out = self._H[self._i:self._i + len(frames)]
        self._i += len(frames)
        return out


class ZeroBatchPredictor:
    """H_hat = 0 for every window: its RMSE equals the RMS of H."""

    probabilistic = False

    def predict_batch(self, frames):
        return np.zeros((len(frames), H_DIM))
