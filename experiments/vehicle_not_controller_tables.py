"""Tables of experiments/vehicle_not_controller.sh's runs (issue 24, route 1): Table I mean, after events and ctrl
shift over training seeds, and the closed-loop cells with the guards on and off (and, for affine models, flown at
tau_(t-1)), with failures and the controller's refused solves.

    python -m experiments.vehicle_not_controller_tables /tmp/affine
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROWS = ("mlp", "mlp_affine", "linear_frame", "linear_frame_affine", "linear_window", "linear_window_affine")
OPEN = (("mean", "open_loop/rmse_norm"), ("after events", "open_loop_events_post/rmse_norm"),
        ("ctrl shift", "open_loop_shift/rmse_norm"))
# (guards, folder, H_hat of an affine model: solved with the command, or at the previous command)
FLOWN = (("on", "closed_loop_on", "solved"), ("off", "closed_loop_off", "solved"),
         ("on", "closed_loop_prev_on", "at tau_(t-1)"), ("off", "closed_loop_prev_off", "at tau_(t-1)"))


def _runs(out: Path, folder: str, row: str) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((out / folder).glob(f"{row}_s*/metrics.json"))
            if p.parent.name.rsplit("_s", 1)[0] == row]


def _mean_std(values) -> str:
    v = np.asarray(values, float)
    return "n/a" if not len(v) else f"{np.mean(v):.3f} ± {np.std(v):.3f}"


def table1(out: Path) -> str:
    lines = ["| model | seeds | " + " | ".join(k for k, _ in OPEN) + " |", "|---" * (len(OPEN) + 2) + "|"]
    for row in ROWS:
        runs = _runs(out, "open_loop", row)
        if runs:
            lines.append(f"| {row} | {len(runs)} | " + " | ".join(_mean_std([r[k] for r in runs]) for _, k in OPEN)
                         + " |")
    return "\n".join(lines)


def _cells(runs: list[dict]) -> list[str]:
    return sorted({k.split("/")[1] for r in runs for k in r if k.endswith("/rmse_mean")})


def table2(out: Path) -> str:
    cells = sorted({c for row in ROWS for _, f, _ in FLOWN for c in _cells(_runs(out, f, row))})
    lines = ["| model | H_hat | guards | seeds | " + " | ".join(cells) + " | failures | refused solves |",
             "|---" * (len(cells) + 6) + "|"]
    for row in ROWS:
        for guards, folder, how in FLOWN:
            runs = _runs(out, folder, row)
            if not runs:
                continue
            vals = []
            for c in cells:  # mean over the seeds whose flights did not all fail
                v = [r[f"closed_loop/{c}/rmse_mean"] for r in runs
                     if r[f"closed_loop/{c}/rmse_mean"] is not None and np.isfinite(r[f"closed_loop/{c}/rmse_mean"])]
                vals.append(_mean_std(v) if v else "n/a")
            fails = sum(int(r["closed_loop/failures"]) for r in runs)
            trials = sum(int(r["closed_loop/trials"]) for r in runs)
            steps = sum(int(r.get("closed_loop/affine_steps", 0)) for r in runs)
            refused = sum(int(r.get("closed_loop/affine_fallbacks", 0)) for r in runs)
            how = how if row.endswith("_affine") else "plain"
            lines.append(f"| {row} | {how} | {guards} | {len(runs)} | " + " | ".join(vals) + f" | {fails}/{trials} | "
                         + (f"{refused}/{steps}" if steps else "n/a") + " |")
    return "\n".join(lines)


def main(argv=None) -> None:
    out = Path((argv or sys.argv[1:])[0])
    print("Table I (normalized RMSE of H_t; affine rows at the logged tau_t), mean ± std over training seeds\n")
    print(table1(out))
    print("\nTable II (position RMSE [m], mean ± std over seeds of the trial means; failures over all flights)\n")
    print(table2(out))


if __name__ == "__main__":
    main()
