"""Pick each model's learning rate from the benchmark's search runs: the lowest final val/rmse_norm wins.

    python -m experiments.lr_choice outputs/benchmark/lr_search [--table experiments/results/lr_search.md]

The search runs are folders `<model>_lr<value>` (experiments/plans/zoo.py writes them: seed 0, a short budget, the
validation windows of the training set, never a benchmark flight). Prints one `<model> <lr>` line per model, the
form the benchmark's lr_choice.txt records; ties go to the smaller learning rate. --table also writes every run's
score as Markdown.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from aermani.atomic_files import write_text
from aermani.eval.metrics import markdown_table

from .runs import read_metrics

RUN = re.compile(r"^(?P<model>.+)_lr(?P<lr>[0-9.eE+-]+)$")
METRIC = "val/rmse_norm"


def scores(search_dir: Path) -> dict[str, dict[float, float]]:
    """model -> {lr: final val/rmse_norm} over the finished search runs."""
    out: dict[str, dict[float, float]] = {}
    for run in sorted(search_dir.iterdir()):
        m = RUN.match(run.name)
        metrics = read_metrics(run) if run.is_dir() and m else {}
        if metrics:
            out.setdefault(m["model"], {})[float(m["lr"])] = float(metrics[METRIC])
    return out


def choose(by_lr: dict[float, float]) -> float:
    return min(sorted(by_lr), key=lambda lr: by_lr[lr])


def table(found: dict[str, dict[float, float]]) -> str:
    rows = []
    for model, by_lr in found.items():
        best = choose(by_lr)
        rows += [[model, f"{lr:g}", f"{v:.4f}", "yes" if lr == best else ""] for lr, v in sorted(by_lr.items())]
    return markdown_table(["model", "learning rate", f"{METRIC} (final)", "chosen"], rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("search_dir", type=Path)
    ap.add_argument("--table", type=Path, help="also write every search run's score here (Markdown)")
    a = ap.parse_args(argv)
    if not a.search_dir.is_dir():
        print(f"error: {a.search_dir} is not a folder of search runs (<model>_lr<value>)", file=sys.stderr)
        return 2
    found = scores(a.search_dir)
    for model, by_lr in found.items():
        print(f"{model} {choose(by_lr):g}")
    if a.table:
        write_text(a.table, table(found))
    return 0


if __name__ == "__main__":
    sys.exit(main())
