"""One dashboard page of a study as a PNG, drawn locally from its runs' logs (no W&B account needed).

    python -m experiments.study.dashboard outputs/study/<study> [--out experiments/results/dashboard_<study>.png]

Top: learning curves (train/loss and val/rmse_norm against step) of every run, one colour per setting, read from
the CSV logger's csv/metrics.csv (and a resumed run's earlier segments), or from the TensorBoard event files under
tensorboard/ where a run has no CSV.
Bottom: the final scores per setting (mean +- std over seeds) from the runs' metrics.json (readout.PLOTTED).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import RESULTS
from ..provenance import pyplot, save_figure
from ..runs import CURVES, run_curves
from .grid import STUDIES, parse_folder
from .readout import PLOTTED, collect, matching, order, stats


def render(study_dir: Path, out: Path) -> Path:
    plt = pyplot()
    study = study_dir.name
    runs = collect(study_dir)
    settings = order(runs, study)
    colors = {s: plt.cm.tab10(i % 10) for i, s in enumerate(settings)}
    keys = matching({k for seeds in runs.values() for m in seeds.values() for k in m}, PLOTTED)
    st = stats(runs, keys)
    ncol = max(len(keys), 1)
    fig = plt.figure(figsize=(3.6 * max(ncol, 3), 7.5), layout="constrained")
    top, bottom = fig.subfigures(2, 1)
    curve_axs = top.subplots(1, len(CURVES))
    labelled = set()
    for folder in sorted(study_dir.iterdir()):
        parsed = parse_folder(folder.name)
        if parsed is None or parsed[0] not in colors:
            continue
        curves = run_curves(folder)
        for ax, k in zip(curve_axs, CURVES):
            if curves.get(k):
                steps, vals = zip(*sorted(curves[k]))
                ax.plot(steps, vals, color=colors[parsed[0]], lw=1, alpha=0.8,
                        label=None if (parsed[0], k) in labelled else parsed[0])  # one legend entry per setting
                labelled.add((parsed[0], k))
    for ax, k in zip(curve_axs, CURVES):
        ax.set_title(k, fontsize=9), ax.set_xlabel("step"), ax.set_yscale("log")
        ax.legend(fontsize=7) if ax.lines else None
    for ax, k in zip(bottom.subplots(1, ncol, squeeze=False)[0], keys):
        have = [s for s in settings if st[s][k][2] > 0]
        ax.bar(range(len(have)), [st[s][k][0] for s in have], yerr=[st[s][k][1] for s in have], capsize=3,
               color=[colors[s] for s in have])
        ax.set_xticks(range(len(have)), have, rotation=45, fontsize=7)
        ax.set_title(k, fontsize=8)
    n = sum(len(s) for s in runs.values())
    fig.suptitle(f"dashboard: group {study} ({STUDIES[study].label}), {n} runs, {len(settings)} settings; "
                 "bars: mean ± std over seeds", fontsize=10)
    return save_figure(fig, out, dpi=100)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study_dir", type=Path)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    if a.study_dir.name not in STUDIES or not a.study_dir.is_dir():
        raise SystemExit(f"{a.study_dir}: expected a study folder named one of {sorted(STUDIES)}")
    out = a.out or RESULTS / f"dashboard_{a.study_dir.name}.png"
    print(render(a.study_dir, out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
