"""Figures (PNG): mission path in 3-D with phases and events, tracking error vs time, H vs H_hat with band, a
training run's learning curves. Every axis says what it shows and in which unit; every figure has a legend."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aermani.atomic_files import save_figure
from aermani.control.mission import PHASES as PHASE_NAMES  # the recorder logs a phase as its index here
from aermani.vehicle import BASE_NAMES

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
    axs[0].plot([], [], "k", label="|e_p|: position error norm")
    for te, kind in log.get("events", []):
        for ax in axs:
            ax.axvline(te, color="r" if kind == "grasp" else "b", ls=":", lw=1,
                       label=kind if ax is axs[0] and kind not in _legend_labels(ax) else None)
    axs[0].legend(fontsize=8, loc="upper right")
    axs[0].set_title(title)
    return _save(fig, path)


def _legend_labels(ax) -> list[str]:
    return ax.get_legend_handles_labels()[1]


def h_labels(h_dim: int, joint_names=()) -> list[str]:
    """Axis labels of the residual's components: H = tau - Mbar chi_ddot has chi's coordinates, forces [N] on
    x, y, z and torques [N m] on the angles (roll, pitch, yaw, the revolute joints)."""
    joints = list(joint_names) or [f"q{i + 1}" for i in range(max(0, h_dim - len(BASE_NAMES)))]
    coords = (list(BASE_NAMES) + joints)[:h_dim]
    return [f"H{i + 1} ({c}) [{'N' if i < 3 else 'N m'}]" for i, c in enumerate(coords)]


def plot_residuals(t, H, H_hat, path, lo=None, hi=None, title: str = "", joint_names=(),
                   band: str = "5-95% of the draws") -> Path:
    """H (black) vs H_hat (blue) per component against flight time, with the predictive band [lo, hi] shaded when
    given; ``joint_names`` name the components past the base's six."""
    plt = _plt()
    t, H, H_hat = np.asarray(t), np.asarray(H), np.asarray(H_hat)
    rows = -(-H.shape[1] // 2)  # two columns, the components down each in turn (4 x 2 for the arm's 8)
    fig, axs = plt.subplots(rows, 2, figsize=(10, 2 * rows), sharex=True, squeeze=False)
    labels = h_labels(H.shape[1], joint_names)
    for i, ax in enumerate(axs.T.ravel()):
        if i >= H.shape[1]:
            ax.set_visible(False)
            continue
        if lo is not None and hi is not None:
            ax.fill_between(t, np.asarray(lo)[:, i], np.asarray(hi)[:, i], color="tab:blue", alpha=0.25, lw=0,
                            label=f"H_hat {band}")
        ax.plot(t, H[:, i], "k", lw=0.8, label="H (label)")
        ax.plot(t, H_hat[:, i], "tab:blue", lw=0.8, label="H_hat (prediction)")
        ax.set_ylabel(labels[i], fontsize=8)
    for ax in axs[-1]:
        ax.set_xlabel("flight time [s]")
    if rows > 1 and H.shape[1] % 2:  # the last row's right panel is hidden: label the one above it
        axs[-2, 1].set_xlabel("flight time [s]")
        axs[-2, 1].xaxis.set_tick_params(labelbottom=True)
    axs[0, 0].legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def plot_learning_curves(metrics_csvs, path, title: str = "") -> Path | None:
    """A training run's curves from its CSV log (csv/metrics.csv, after a resume with the earlier parts'
    metrics.<n>.csv): the training loss and every logged validation RMSE against optimizer steps. None when the log
    holds no step-indexed loss (a closed-form fit)."""
    import csv

    rows = []
    for part in [metrics_csvs] if isinstance(metrics_csvs, (str, Path)) else metrics_csvs:
        with open(part, newline="") as f:
            rows += list(csv.DictReader(f))
    series: dict[str, list[tuple[int, float]]] = {}
    for r in rows:
        if not r.get("step"):
            continue
        for key in ("train/loss", "val/rmse_norm", "val/rmse_norm_1sample"):
            if r.get(key):
                series.setdefault(key, []).append((int(float(r["step"])), float(r[key])))
    if not series.get("train/loss"):
        return None
    for points in series.values():
        points.sort()
    plt = _plt()
    fig, (loss_ax, val_ax) = plt.subplots(1, 2, figsize=(10, 3.5))
    steps, loss = zip(*series["train/loss"])
    loss_ax.plot(steps, loss, "k", lw=0.8, label="train/loss (the model's objective, per logged batch)")
    loss_ax.set_xlabel("optimizer step"), loss_ax.set_ylabel("training loss [model units]")
    if min(loss) > 0:
        loss_ax.set_yscale("log")
    loss_ax.legend(fontsize=7)
    for key, style in (("val/rmse_norm", "o-"), ("val/rmse_norm_1sample", "x:")):
        if series.get(key):
            val_ax.plot(*zip(*series[key]), style, ms=3, lw=0.8, label=key)
    val_ax.set_xlabel("optimizer step"), val_ax.set_ylabel("validation RMSE of H [normalized, 1 = std]")
    if val_ax.lines:
        val_ax.legend(fontsize=7)
    else:
        val_ax.text(0.5, 0.5, "no validation yet", ha="center", transform=val_ax.transAxes)
        val_ax.plot([], [], label="val/rmse_norm (none logged)")
        val_ax.legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)
