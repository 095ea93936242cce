"""The benchmark's headline figure: Table I's mean score and Table II's four cells per method, mean +- std over
training seeds (error bars), from the run folders experiments/plans/benchmark.py writes.

    python -m experiments.benchmark_figure outputs/benchmark [--out experiments/results/benchmark.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .provenance import pyplot, save_figure
from .tables import LABEL, by_method, closed_loop_cells


def _bars(ax, methods: list[str], runs: dict, key: str, title: str) -> None:
    """One bar per method that has `key` (row i = methods[i]; rows without it stay empty)."""
    rows = [i for i, n in enumerate(methods) if key in runs.get(n, {})]
    means = [runs[methods[i]][key] for i in rows]
    stds = [runs[methods[i]].get(f"{key}@std", 0.0) for i in rows]
    ax.barh(rows, means, xerr=stds, color="tab:blue", alpha=0.75, capsize=3)
    ax.set_title(title, fontsize=9)
    ax.grid(axis="x", alpha=0.3)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--out", type=Path, default=Path("experiments/results/benchmark.png"))
    a = ap.parse_args(argv)
    open_runs, closed_runs = by_method(a.root / "open_loop"), by_method(a.root / "closed_loop")
    cells = closed_loop_cells(closed_runs)
    methods = list({**closed_runs, **open_runs})
    seeds = {n: {**closed_runs, **open_runs}[n]["@seeds"] for n in methods}
    plt = pyplot()
    fig, axes = plt.subplots(1, 1 + len(cells), figsize=(3 + 2.6 * (1 + len(cells)), 4.2), sharey=True)
    _bars(axes[0], methods, open_runs, "open_loop/rmse_norm", "Table I: normalized RMSE\n(validation flight)")
    for ax, cell in zip(axes[1:], cells):
        _bars(ax, methods, closed_runs, f"closed_loop/{cell}/rmse_mean", f"Table II {cell}\nposition RMSE [m]")
    axes[0].set_yticks(range(len(methods)), [f"{LABEL.get(n, n)} ({seeds[n]})" for n in methods], fontsize=7)
    axes[0].invert_yaxis()
    fig.suptitle("mean ± std over training seeds (seeds in brackets)", fontsize=9)
    fig.tight_layout()
    print(save_figure(fig, a.out))


if __name__ == "__main__":
    main()
