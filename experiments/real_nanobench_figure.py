"""H against the prediction over one NanoBench test flight, with the battery voltage beside it.

    python -m experiments.real_nanobench_figure --data <release folder> --split path \
        --run outputs/real_nanobench/path/train/regime_diffusion_s0 --run .../diffusion_s0 [--flight KEY] \
        --out experiments/results/real_nanobench_flight.png

Each --run is a trained run folder (its predictor); the first test flight of the split is drawn unless --flight
names one. Probabilistic models are drawn at the mean of 16 samples (the open loop's point estimate). Rows: the
world forces H1..H3 (the thrust-axis residual H3 on top), then the logged battery voltage (analysis only: no model
here reads it unless its run was trained with data.oracle_inputs).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .provenance import pyplot, save_figure
from .runs import read_metrics


def flight_windows(dm, key: str | None):
    """(key, frames, H, t, vbat) of one test flight of the DataModule's split."""
    from aermani.data.windows import gather_windows, window_starts

    v = dm.dataset.validation
    names = [f["key"] for f in dm.dataset.meta["flights"]]
    ids = sorted(set(np.unique(v["flight"]).tolist()))
    fid = ids[0] if key is None else names.index(key)
    if fid not in ids:
        raise SystemExit(f"flight {key!r} is not a test flight of this split; they are {[names[i] for i in ids]}")
    ends = window_starts(v["segment"], dm.L, dm.S)
    ends = ends[v["flight"][ends] == fid]
    frames, H = gather_windows(v, ends, dm.L, dm.S, extra=dm.oracle)
    return names[fid], frames, H[:, 0], v["t"][ends], v["vbat"][ends]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", required=True)
    ap.add_argument("--run", action="append", type=Path, required=True)
    ap.add_argument("--flight")
    ap.add_argument("--out", type=Path, default=Path("experiments/results/real_nanobench_flight.png"))
    a = ap.parse_args(argv)
    from aermani.data.datamodule import FlightDataModule
    from aermani.conventions import run_artifact
    from aermani.runtime.batch import BatchPredictor

    preds, key, t, H, vbat = {}, None, None, None, None
    for run in a.run:
        p = BatchPredictor(run_artifact(run), seed=0)
        cfg = read_metrics(run)
        oracle = ["vbat"] if p.artifact.spec.extra_dim else []
        dm = FlightDataModule({"source": "nanobench", "path": a.data, "split": a.split, "vehicle": "crazyflie",
                               "oracle_inputs": oracle}, p.artifact.spec)
        dm.setup()
        key, frames, H, t, vbat = flight_windows(dm, a.flight)
        pred = p.sample_batch(frames, 16).mean(0) if p.probabilistic else p.predict_batch(frames)
        preds[run.name] = (pred, cfg)
    gap = np.flatnonzero(np.diff(t) > 0.015) + 1  # cut rows (stale commands, Vicon gaps): no line across them
    brk = lambda x: np.insert(np.asarray(x, float), gap, np.nan, axis=0)  # noqa: E731
    t, H, vbat = brk(t), brk(H), brk(vbat)
    preds = {k: (brk(p_), c) for k, (p_, c) in preds.items()}
    plt = pyplot()
    fig, ax = plt.subplots(4, 1, figsize=(10, 8.5), sharex=True, gridspec_kw={"height_ratios": [2, 1, 1, 1]})
    for row, comp, name in ((0, 2, "H3 (world z force) [N]"), (1, 0, "H1 (x) [N]"), (2, 1, "H2 (y) [N]")):
        for run, (pred, _) in preds.items():
            ax[row].plot(t, pred[:, comp], lw=0.8, alpha=0.85, label=run)
        ax[row].plot(t, H[:, comp], color="k", lw=1.3, label="H (label)", zorder=5)
        ax[row].set_ylabel(name)
    ax[0].legend(fontsize=8, loc="upper right")
    ax[3].plot(t, vbat, color="tab:red", lw=1.0)
    ax[3].set_ylabel("battery [V]")
    ax[3].set_xlabel(f"time in {key} [s] (test flight of split {a.split!r})")
    fig.suptitle(f"NanoBench {key}: residual against the open-loop prediction, battery voltage beside it")
    fig.tight_layout()
    save_figure(fig, a.out)
    print(a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
