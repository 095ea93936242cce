"""Table I of runs trained on different training sets, on one scale.

A run's open-loop table divides each H component's RMSE by its own training set's H std. Runs trained under
another data protocol (data.collection=excite, whose ASMC-flown flights spread H far wider on the attitude rows)
would then score lower on the same flights for no reason; here every run's physical RMSE per component
(``<flight>/rmse/H<i>`` in its metrics.json) is divided by the std of one reference run's training set instead.

    python -m experiments.common_scale --reference <pid run>/predictor <open-loop folder> [<open-loop folder> ...]
    python -m experiments.common_scale --reference ... --step 1 <diffusion open-loop folders>   # the H^1 rows

Prints one row per folder and, for folders named <name>_s<seed>, the mean +- std over seeds per name.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

COLUMNS = {"mean": "open_loop", "events": "open_loop_events", "after events": "open_loop_events_post",
           "ctrl shift": "open_loop_shift"}


def rescored(metrics: dict, h_std: np.ndarray, step: int = 0) -> dict[str, float]:
    """column -> mean over components of physical RMSE / h_std (the diffusion step's rows when ``step`` has them)."""
    out = {}
    for column, prefix in COLUMNS.items():
        p = f"{prefix}_step{step}" if step and f"{prefix}_step{step}/rmse/H1" in metrics else prefix
        rmse = np.array([metrics[f"{p}/rmse/H{i + 1}"] for i in range(len(h_std))])
        out[column] = float(np.mean(rmse / h_std))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reference", required=True, help="a run's predictor: its training set's H std is the scale")
    ap.add_argument("--step", type=int, default=0, help="diffusion: score the H^step rows (0: the point estimate)")
    ap.add_argument("folders", nargs="+", type=Path, help="open-loop run folders (each with metrics.json)")
    a = ap.parse_args(argv)
    from aermani.runtime.batch import BatchPredictor

    h_std = np.asarray(BatchPredictor(a.reference).h_std, dtype=float).reshape(-1)
    print(f"scale: H std of {a.reference}'s training set: {np.round(h_std, 3).tolist()}")
    print("| run | " + " | ".join(COLUMNS) + " | own-scale mean |\n|---|" + "---|" * (len(COLUMNS) + 1))
    groups: dict[str, list[dict]] = {}
    for folder in a.folders:
        m = json.loads((folder / "metrics.json").read_text())
        row = rescored(m, h_std, a.step)
        own = m.get(f"open_loop_step{a.step}/rmse_norm", m["open_loop/rmse_norm"])
        print(f"| {folder.parent.parent.name}/{folder.name} | " + " | ".join(f"{v:.3f}" for v in row.values())
              + f" | {own:.3f} |")
        groups.setdefault(f"{folder.parent.parent.name}/{re.sub(r'_s[0-9]+$', '', folder.name)}", []).append(row)
    print("\n| runs (seeds) | " + " | ".join(COLUMNS) + " |\n|---|" + "---|" * len(COLUMNS))
    for name, rows in groups.items():
        # the benchmark tables' spread: the sample std over seeds (experiments/tables.py)
        ddof = 1 if len(rows) > 1 else 0
        cells = [f"{np.mean([r[c] for r in rows]):.3f} ± {np.std([r[c] for r in rows], ddof=ddof):.3f}"
                 for c in COLUMNS]
        print(f"| {name} ({len(rows)}) | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
