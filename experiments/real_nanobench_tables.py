"""The real-data Table I pages from the folders experiments/plans/real_nanobench.py writes: one headline table (method
x split, the Table I mean over H1..H6 and CRPS, mean +- std over training seeds) and each split's full Table I.

    python -m experiments.real_nanobench_tables outputs/real_nanobench [--splits path speed controller battery]

Diffusion models are read at H^0 (the full reverse process: this open-loop page has no closed loop to fly H^1);
each split's full table below gives both. Prints Markdown.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from aermani.data.nanobench_splits import NAMES as SPLITS
from aermani.eval.metrics import markdown_table

from .tables import LABEL, by_method, mean_std_cell, table1

SPLIT_LABEL = {"path": "(i) unseen path", "speed": "(ii) unseen speed", "controller": "(iii) unseen controller",
               "battery": "(iv) unseen battery"}


def headline(out: Path, splits) -> str:
    runs = {s: by_method(out / s / "open_loop") for s in splits if (out / s / "open_loop").is_dir()}
    methods = []
    for r in runs.values():
        methods += [m for m in r if m not in methods]
    headers = ["method", "seeds"] + [f"{SPLIT_LABEL[s]} mean" for s in runs] + [f"{SPLIT_LABEL[s]} CRPS" for s in runs]
    rows = []
    for m in methods:
        seeds = max(r[m]["@seeds"] for r in runs.values() if m in r)
        row = [LABEL.get(m, m), str(seeds)]
        row += [mean_std_cell(r[m], "open_loop/rmse_norm") if m in r else "n/a" for r in runs.values()]
        row += [mean_std_cell(r[m], "open_loop/crps") if m in r else "n/a" for r in runs.values()]
        rows.append(row)
    return markdown_table(headers, rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--splits", nargs="+", default=list(SPLITS))
    a = ap.parse_args(argv)
    parts = ["### Table I on real flights: normalized RMSE of H on each split's test flights (mean over H1..H6)\n\n"
             + headline(a.out, a.splits)]
    for s in a.splits:
        if (a.out / s / "open_loop").is_dir():
            parts.append(f"### Split {SPLIT_LABEL[s]}: Table I\n\n" + table1(a.out / s / "open_loop"))
    print("\n".join(parts), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
