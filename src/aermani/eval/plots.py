"""Figures (PNG): mission path in 3-D with phases and events, tracking error vs time, H vs H_hat with band."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aermani.control.mission import PHASES as PHASE_NAMES  # the recorder logs a phase as its index here
from aermani.files import save_figure

_COLORS = ("0.6", "tab:gray", "tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> Path:
    try:
        return save_figure(fig, path, dpi=110, bbox_inches="tight")
    finally:
        _plt().close(fig)


def _event_index(t, events):
    return [(int(np.searchsorted(t, te)), kind) for te, kind in events if te <= t[-1]]


def plot_mission(log: dict, path, title: str = "") -> Path:
    """3-D flown path coloured by phase, reference dashed, grasp (o) and release (x) marked."""
    plt = _plt()
    t, chi, chi_d, ph = log["t"], log["chi"], log["chi_d"], log["phase"]
    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(chi_d[:, 0], chi_d[:, 1], chi_d[:, 2], "k--", lw=0.8, label="reference")
    for i, name in enumerate(PHASE_NAMES):
        m = ph == i
        if m.any():
            ax.plot(chi[m, 0], chi[m, 1], chi[m, 2], ".", ms=1.5, color=_COLORS[i], label=name)
    for idx, kind in _event_index(t, log.get("events", [])):
        idx = min(idx, len(t) - 1)
        ax.scatter(*chi[idx, :3], marker="o" if kind == "grasp" else "x", s=60, color="k")
        ax.text(*chi[idx, :3], f" {kind}")
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=7, markerscale=5)
    return _save(fig, path)


def plot_tracking_error(log: dict, path, title: str = "") -> Path:
    """Position error norm and per-axis errors vs time; events as vertical lines."""
    plt = _plt()
    t = log["t"]
    e = log["chi"][:, :3] - log["chi_d"][:, :3]
    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axs[0].plot(t, np.linalg.norm(e, axis=1), "k")
    axs[0].set_ylabel("|e_p| [m]")
    for i, n in enumerate("xyz"):
        axs[1].plot(t, e[:, i], label=n)
    axs[1].set_ylabel("e [m]"), axs[1].set_xlabel("t [s]"), axs[1].legend(fontsize=8)
    for te, kind in log.get("events", []):
        for ax in axs:
            ax.axvline(te, color="r" if kind == "grasp" else "b", ls=":", lw=1)
    axs[0].set_title(title)
    return _save(fig, path)


def plot_residuals(t, H, H_hat, path, lo=None, hi=None, title: str = "") -> Path:
    """H (black) vs H_hat (blue) per component, with the predictive band [lo, hi] shaded when given."""
    plt = _plt()
    t, H, H_hat = np.asarray(t), np.asarray(H), np.asarray(H_hat)
    rows = -(-H.shape[1] // 2)  # two columns, the components down each in turn (4 x 2 for the arm's 8)
    fig, axs = plt.subplots(rows, 2, figsize=(10, 2 * rows), sharex=True, squeeze=False)
    for i, ax in enumerate(axs.T.ravel()):
        if i >= H.shape[1]:
            ax.set_visible(False)
            continue
        if lo is not None and hi is not None:
            ax.fill_between(t, np.asarray(lo)[:, i], np.asarray(hi)[:, i], color="tab:blue", alpha=0.25, lw=0)
        ax.plot(t, H[:, i], "k", lw=0.8, label="H")
        ax.plot(t, H_hat[:, i], "tab:blue", lw=0.8, label="H_hat")
        ax.set_ylabel(f"H{i + 1}")
    axs[0, 0].legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)
