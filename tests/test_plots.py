"""Every figure the package writes can be read without its code: each visible panel names its axes (with a unit in
brackets where the quantity has one) and the figure has a legend; checked on the Figure as it is saved."""

from __future__ import annotations

import re

import numpy as np
import pytest


@pytest.fixture
def saved(monkeypatch):
    """The figures saved while the test runs, inspected before they are written and closed."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    figures = []
    original = Figure.savefig

    def keep(fig, *args, **kwargs):
        figures.append(_describe(fig))
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    return figures


def _describe(fig) -> dict:
    panels = []
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        labels = {"x": ax.get_xlabel(), "y": ax.get_ylabel()}
        if hasattr(ax, "get_zlabel"):
            labels["z"] = ax.get_zlabel()
        # a panel that shares its x axis with one below it (ticks hidden) is labelled by that one
        shared_hidden = not any(t.get_visible() and t.get_text() for t in ax.get_xticklabels()) and \
            len(ax.get_shared_x_axes().get_siblings(ax)) > 1
        panels.append({"labels": labels, "shared_hidden": shared_hidden,
                       "legend": ax.get_legend() is not None})
    lines = [list(line.get_xdata()) for ax in fig.axes for line in ax.get_lines()]
    return {"panels": panels, "legend": bool(fig.legends) or any(p["legend"] for p in panels), "lines": lines}


def _check(figure: dict, name: str) -> None:
    assert figure["legend"], f"{name}: no legend"
    for i, p in enumerate(figure["panels"]):
        for axis, label in p["labels"].items():
            if axis == "x" and not label and p["shared_hidden"]:
                continue
            assert label, f"{name}: panel {i} has no {axis} label"
        assert re.search(r"\[[^\]]+\]", p["labels"]["y"]), f"{name}: panel {i} y label has no unit: {p['labels']}"


def _flight_log(n=400):
    t = np.linspace(0, 20, n)
    chi = np.zeros((n, 8))
    chi[:, 0], chi[:, 2] = np.sin(t / 3), 1.0
    return {"t": t, "chi": chi, "chi_d": chi + 0.01, "phase": (t // 5).astype(int),
            "events": [(6.0, "grasp"), (14.0, "release")]}


def test_closed_loop_figures_label_axes_and_the_grasp_and_release_lines(saved, tmp_path):
    from aermani.eval.plots import plot_mission, plot_tracking_error

    plot_mission(_flight_log(), tmp_path / "path.png", title="m")
    plot_tracking_error(_flight_log(), tmp_path / "error.png", title="m")
    assert len(saved) == 2
    for fig, name in zip(saved, ("path", "error")):
        _check(fig, name)


def test_tracking_error_legend_names_grasp_and_release(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    legends = []
    original = Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda fig, *a, **k: (
        legends.append([t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]),
        original(fig, *a, **k))[1])
    from aermani.eval.plots import plot_tracking_error

    plot_tracking_error(_flight_log(), tmp_path / "error.png")
    assert {"grasp", "release"} <= set(legends[0]) and legends[0].count("grasp") == 1


def test_h_vs_hat_names_components_with_units_and_the_time_axis(saved, tmp_path):
    from aermani.eval.plots import h_labels, plot_residuals

    t = np.arange(100) / 100.0
    H = np.random.default_rng(0).normal(size=(100, 8))
    plot_residuals(t, H, H * 0.9, tmp_path / "h.png", lo=H - 1, hi=H + 1, joint_names=("alpha1", "alpha2"))
    _check(saved[0], "h_vs_hat")
    ys = [p["labels"]["y"] for p in saved[0]["panels"]]
    assert sorted(ys) == sorted(h_labels(8, ("alpha1", "alpha2")))
    assert {"H1 (x) [N]", "H6 (yaw) [N m]", "H8 (alpha2) [N m]"} <= set(ys)
    assert {p["labels"]["x"] for p in saved[0]["panels"]} >= {"flight time [s]"}
    plot_residuals(t, H[:, :7], H[:, :7], tmp_path / "h7.png")  # odd width: the hidden panel's neighbour is labelled
    _check(saved[1], "h_vs_hat, 7 components")


def test_learning_curves_from_a_csv_log(saved, tmp_path):
    from aermani.eval.plots import plot_learning_curves

    log = tmp_path / "metrics.csv"
    rows = ["epoch,step,train/loss,val/rmse_norm"] + [f"0,{s},{1.0 / (s + 1)}," for s in range(0, 100, 10)]
    rows += ["0,49,,0.8", "0,99,,0.6"]
    log.write_text("\n".join(rows) + "\n")
    assert plot_learning_curves(log, tmp_path / "curves.png").is_file()
    _check(saved[0], "learning curves")
    assert [p["labels"]["x"] for p in saved[0]["panels"]] == ["optimizer step", "optimizer step"]
    earlier = tmp_path / "metrics.0.csv"  # a resumed run: the part before the resume, kept beside the log
    earlier.write_text("epoch,step,train/loss,val/rmse_norm\n0,5,2.0,\n0,9,,0.9\n")
    plot_learning_curves([earlier, log], tmp_path / "resumed.png")
    loss_steps = saved[1]["lines"][0]
    assert loss_steps[0] == 0 and 5 in loss_steps and loss_steps == sorted(loss_steps)
    log.write_text("epoch,step,val/rmse_norm\n0,0,0.7\n")  # a closed-form fit: no curve to draw
    assert plot_learning_curves(log, tmp_path / "none.png") is None


def test_a_dataset_flight_figure_labels_every_panel(saved, tmp_path):
    from aermani.data.plot import plot_flight
    from aermani.vehicle import load_vehicle

    n = 300
    t = np.arange(n) / 100.0
    arrays = {"t": t, "chi": np.zeros((n, 8)), "chi_d": np.zeros((n, 8)), "H": np.ones((n, 8)),
              "payload_mass": np.where(t > 1, 0.2, 0.0)}
    plot_flight(arrays, tmp_path / "flight.png", load_vehicle("arm"))
    _check(saved[0], "dataset flight")
