"""History/horizon windows over flight arrays (docs/design.md §2, §4), fully vectorized.

Frame j = (chi_j, chi_dot_j, tau_{j-1}), 3 (6+n) wide (the vehicle's widths, read from the arrays). A window ending
at t holds frames t-L..t and targets H_t..H_{t+S-1}. It is valid when every sample it touches, tau_{t-L-1} through
H_{t+S-1}, lies in one contiguous segment run: t-L-1 >= segment start and t+S-1 <= segment end.
"""

from __future__ import annotations

import numpy as np


def _check_LS(L: int, S: int) -> None:
    if int(L) < 1:
        raise ValueError(f"history L must be >= 1, got L={L}")
    if int(S) < 1:
        raise ValueError(f"horizon S must be >= 1, got S={S}")


def window_starts(segment: np.ndarray, L: int, S: int) -> np.ndarray:
    """Valid window end indices t (int64, ascending)."""
    _check_LS(L, S)
    segment = np.asarray(segment)
    n = len(segment)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    # Run id per sample: a repeated id after another segment still counts as a new run.
    run = np.concatenate([[0], np.cumsum(segment[1:] != segment[:-1])])
    t = np.arange(L + 1, n - S + 1, dtype=np.int64)
    return t[run[t - L - 1] == run[t + S - 1]]


def frame_array(arrays: dict, extra: tuple = ()) -> np.ndarray:
    """Per-sample frames (N, 3 D + len(extra)), D = chi's width: row j = (chi_j, chi_dot_j, tau_{j-1}, then the
    per-sample fields ``extra`` names at j: the oracle inputs); row 0's tau part is zero (never used by a valid
    window)."""
    return frame_rows(arrays, slice(None), extra)


def frame_rows(arrays: dict, rows, extra: tuple = ()) -> np.ndarray:
    """Rows ``rows`` (a slice of consecutive rows or an index array) of frame_array(arrays, extra), computed from those
    rows alone (a large, memory-mapped dataset never has its whole frame array built)."""
    chi, chi_dot, tau = (arrays[k] for k in ("chi", "chi_dot", "tau"))
    if not chi.shape[1:] == chi_dot.shape[1:] == tau.shape[1:]:
        raise ValueError(f"chi {chi.shape}, chi_dot {chi_dot.shape} and tau {tau.shape} must have one width")
    if isinstance(rows, slice):
        lo, hi, step = rows.indices(len(chi))
        rows = slice(lo, max(hi, lo)) if step == 1 else np.arange(lo, hi, step)
    if isinstance(rows, slice):  # consecutive rows: tau_{j-1} is the block shifted by one
        lo, hi = rows.start, rows.stop
        tau_prev = np.zeros((hi - lo, *tau.shape[1:]), dtype=tau.dtype)
        if hi > lo:
            tau_prev[int(lo == 0):] = tau[max(lo - 1, 0):hi - 1]
    else:
        rows = np.asarray(rows, dtype=np.int64)
        tau_prev = np.where((rows > 0)[:, None], np.asarray(tau)[np.maximum(rows - 1, 0)], 0).astype(tau.dtype)
    cols = [np.asarray(arrays[k][rows], dtype=np.float64).reshape(len(tau_prev), 1) for k in extra]  # oracle inputs
    return np.concatenate([chi[rows], chi_dot[rows], tau_prev, *cols], axis=1)


def gather_windows(arrays: dict, t_idx: np.ndarray, L: int, S: int, frames: np.ndarray | None = None,
                   extra: tuple = ()):
    """frames (n, L+1, 3 D) and H (n, S, D) for window ends t_idx, in the arrays' units and dtype.
    Pass a precomputed ``frames`` (from frame_array) to avoid rebuilding its rows."""
    _check_LS(L, S)
    t_idx = np.asarray(t_idx, dtype=np.int64)
    rows = t_idx[:, None] + np.arange(-L, 1)
    H = np.asarray(arrays["H"])
    F = frame_rows(arrays, rows.ravel(), extra).reshape(*rows.shape, -1) if frames is None else frames[rows]
    return F, H[t_idx[:, None] + np.arange(S)]


def gather_tau(arrays: dict, t_idx: np.ndarray, S: int) -> np.ndarray:
    """The logged commands tau_t..tau_{t+S-1} (n, S, D) of window ends t_idx: what a control-affine residual
    (models/residual_form.py) is evaluated at; inside the window's segment by window_starts' rule."""
    _check_LS(1, S)
    t_idx = np.asarray(t_idx, dtype=np.int64)
    return np.asarray(arrays["tau"])[t_idx[:, None] + np.arange(S)]


def covered_mask(n: int, t_idx: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Boolean (n,) mask of samples t+lo .. t+hi covered by any window end t (difference array)."""
    diff = np.zeros(n + 1, dtype=np.int64)
    t_idx = np.asarray(t_idx, dtype=np.int64)
    np.add.at(diff, t_idx + lo, 1)
    np.add.at(diff, t_idx + hi + 1, -1)
    return np.cumsum(diff[:-1]) > 0


def split_windows(segment: np.ndarray, L: int, S: int, val_fraction: float, seed: int,
                  heldout: list | None = None) -> tuple[np.ndarray, ...]:
    """(train_segments, val_segments, train_ends, val_ends): the ``heldout`` segment ids when the source states
    them (nanobench: whole flights), else ``val_fraction`` of the ids (at least one when > 0, never all) chosen by
    ``seed``, so overlapping windows never straddle train and validation. Raises ValueError when no training
    window remains."""
    segs = np.unique(segment)
    if heldout is not None:
        val_segments = np.asarray(heldout, dtype=np.int64)
    else:
        vf = float(val_fraction)
        n_val = 0 if vf == 0 or len(segs) < 2 else min(len(segs) - 1, max(1, int(round(vf * len(segs)))))
        val_segments = np.sort(np.random.default_rng(seed).permutation(segs)[:n_val])
    train_segments = np.setdiff1d(segs, val_segments)
    ends = window_starts(segment, L, S)
    in_val = np.isin(np.asarray(segment)[ends], val_segments)
    if not (~in_val).any():
        held = f", {len(val_segments)} held out for validation" if len(val_segments) else ""
        raise ValueError(f"no training windows: a window needs L+S+1={L + S + 1} consecutive samples of one "
                         f"segment; the training data holds {len(segment)} samples in {len(segs)} segment(s){held}")
    return train_segments, val_segments, ends[~in_val], ends[in_val]
