"""Scores and the files that carry them: RMSE, sample CRPS, interval coverage, metrics.json, Markdown tables."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from aermani.atomic_files import atomic_write


def rmse(pred, target, axis=0) -> np.ndarray:
    """Root mean square of (pred - target) over ``axis``."""
    d = np.asarray(pred, float) - np.asarray(target, float)
    return np.sqrt(np.mean(d * d, axis=axis))


def crps_samples(samples, target) -> np.ndarray:
    """Sample CRPS, E|X - y| - 0.5 E|X - X'|, per component, averaged over the N points.
    samples (n, N, D), target (N, D) -> (D,). Uses the sorted-sample identity (O(n log n))."""
    x = np.sort(np.asarray(samples, float), axis=0)
    y = np.asarray(target, float)
    n = x.shape[0]
    term1 = np.mean(np.abs(x - y[None]), axis=0)
    w = (2 * np.arange(1, n + 1) - n - 1).reshape(-1, *([1] * (x.ndim - 1)))
    term2 = np.sum(w * x, axis=0) / (n * n)  # = 0.5 E|X - X'|
    return np.mean(term1 - term2, axis=0)


def coverage(samples, target, lo: float = 0.05, hi: float = 0.95) -> np.ndarray:
    """Fraction of targets inside the [lo, hi] sample-quantile interval, per component. -> (D,)"""
    s = np.asarray(samples, float)
    q_lo, q_hi = np.quantile(s, lo, axis=0), np.quantile(s, hi, axis=0)
    y = np.asarray(target, float)
    return np.mean((y >= q_lo) & (y <= q_hi), axis=0)


def _clean(v):
    if isinstance(v, (np.floating, np.integer)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None  # strict JSON has no NaN; a missing score reads as null
    return v


def write_metrics_json(path, metrics: dict, merge: bool = True) -> Path:
    """Write a flat {name: number} object atomically (temporary file, then rename). With merge, keys already in
    the file that this call does not set are kept, so open- and closed-loop runs can share one metrics.json."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = {}
    if merge and path.exists():
        try:
            out = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            out = {}
    out.update({str(k): _clean(v) for k, v in metrics.items()})
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(out, indent=1, sort_keys=True))
    return path


def markdown_table(headers, rows) -> str:
    """A GitHub Markdown table; floats printed with 3 decimals."""
    fmt = lambda v: f"{v:.3f}" if isinstance(v, float) else str(v)  # noqa: E731
    lines = ["| " + " | ".join(map(str, headers)) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def table2_markdown(metrics: dict, method: str, payloads_g, speeds) -> str:
    """Paper Table II layout: one row per method, columns payload x speed, cells 'mean ± std (failures)'."""
    headers, row = ["Method"], [method]
    for p in payloads_g:
        for v in speeds:
            key = f"closed_loop/{cell_name(p, v)}"
            headers.append(f"{p:g} g, {v:g} m/s")
            m, s, f = (metrics.get(f"{key}/{k}") for k in ("rmse_mean", "rmse_std", "failures"))
            cell = "n/a" if m is None or not np.isfinite(m) else f"{m:.3f} ± {s:.3f}"
            row.append(cell + (f" ({int(f)} fail)" if f else ""))
    return markdown_table(headers, [row])


def cell_name(payload_g: float, speed: float) -> str:
    """'p300_v0.75', 'p500_v1.0': the speed's full value (0.75 and 0.8 stay apart), at least one decimal."""
    v = repr(float(speed))
    return f"p{float(payload_g):g}_v{v}"
