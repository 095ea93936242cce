"""Tables of experiments/onpolicy_rounds.sh's runs (issue 24, route 3): per chain (model, seed) and round, Table I on
the PID training set's H std (experiments/common_scale.py; diffusion at the H^1 the closed loop flies, as the
benchmark's Table I), the reduced Table II with the guards on and off (failures and when they happened), the same two
over training seeds per model and round, the on-policy flights each round added, and the slope row of
experiments/feedback_path.py.

    python -m experiments.onpolicy_tables /tmp/onpolicy --reference /tmp/onpolicy/train/linear_window_s0_r0/predictor
"""

from __future__ import annotations

import argparse
import csv
import json
import re
from pathlib import Path

import numpy as np

from experiments.common_scale import COLUMNS, rescored
from experiments.learning_curves import FLAT, flattening, seed_mean
from experiments.runs import run_curves

RUN = re.compile(r"^(?P<chain>(?P<model>.+)_s\d+)_r(?P<round>\d+)$")


def _runs(out: Path) -> dict[str, list[tuple[int, str]]]:
    """chain -> [(round, run name)] of the trained runs, rounds in order."""
    chains: dict[str, list[tuple[int, str]]] = {}
    for p in sorted((out / "train").glob("*/metrics.json")):
        m = RUN.match(p.parent.name)
        if m:
            chains.setdefault(m["chain"], []).append((int(m["round"]), p.parent.name))
    return {k: sorted(v) for k, v in chains.items()}


def _json(p: Path) -> dict | None:
    return json.loads(p.read_text()) if p.is_file() else None


def _table1_row(out: Path, name: str, h_std: np.ndarray) -> tuple[dict | None, dict | None]:
    """(the run's metrics, its Table I columns on the reference scale; diffusion at H^1), or (None, None)."""
    m = _json(out / "open_loop" / name / "metrics.json")
    return (None, None) if m is None else (m, rescored(m, h_std, step=1))


def table1(out: Path, h_std: np.ndarray) -> str:
    lines = ["| chain | round | " + " | ".join(COLUMNS) + " | own-scale mean |", "|---" * (len(COLUMNS) + 3) + "|"]
    for chain, rounds in _runs(out).items():
        for r, name in rounds:
            m, row = _table1_row(out, name, h_std)
            if m is None:
                continue
            lines.append(f"| {chain} | {r} | " + " | ".join(f"{v:.3f}" for v in row.values())
                         + f" | {m['open_loop/rmse_norm']:.3f} |")
    return "\n".join(lines)


def _trials(folder: Path) -> str:
    """The failed trials' times (t_fail - t_handover, s after the hand-over)."""
    p = folder / "closed_loop_trials.csv"
    if not p.is_file():
        return ""
    rows = [r for r in csv.DictReader(p.open()) if r["failed"] == "True"]
    return ", ".join(f"{float(r['t_fail']) - float(r['t_handover']):.2f} s" for r in rows)


def _m(v) -> str:
    """A cell's RMSE; n/a where every trial failed (metrics.json holds null)."""
    return "n/a" if v is None or not np.isfinite(v) else f"{v:.3f}"


def table2(out: Path) -> str:
    lines = ["| chain | round | guards | cells: RMSE [m] (failures/trials) | failed after hand-over |",
             "|---|---|---|---|---|"]
    for chain, rounds in _runs(out).items():
        for r, name in rounds:
            for g in ("on", "off"):
                m = _json(out / f"closed_loop_{g}" / name / "metrics.json")
                if m is None:
                    continue
                cells = sorted({k.split("/")[1] for k in m if k.endswith("/rmse_mean")})
                text = ", ".join(f"{c} {_m(m[f'closed_loop/{c}/rmse_mean'])} ({m[f'closed_loop/{c}/failures']}/"
                                 f"{m[f'closed_loop/{c}/trials']})" for c in cells)
                lines.append(f"| {chain} | {r} | {g} | {text} | {_trials(out / f'closed_loop_{g}' / name)} |")
    return "\n".join(lines)


def _spread(values: list[float]) -> str:
    """mean ± sample std over seeds (the benchmark tables' spread), n/a for none."""
    v = [x for x in values if x is not None and np.isfinite(x)]
    if not v:
        return "n/a"
    return f"{np.mean(v):.3f} ± {np.std(v, ddof=1) if len(v) > 1 else 0.0:.3f}" + ("" if len(v) == len(values) else
                                                                                 f" ({len(v)} of {len(values)})")


def _flat(out: Path, names: list[str]) -> str:
    """The benchmark's budget rule on the seeds' mean curve (experiments/learning_curves.py): its improvement over
    the last third of the steps, and whether that is under the rule's 2%; "fit" for a closed-form model."""
    curves = [sorted(c) for c in (run_curves(out / "train" / n).get("val/rmse_norm", []) for n in names)]
    if not all(len(c) > 1 for c in curves):
        return "fit"
    change = flattening(*seed_mean(curves))
    return f"{'yes' if change < FLAT else 'no'} ({100 * change:+.1f}%)"


def by_model(out: Path, h_std: np.ndarray, flown: str = "closed_loop") -> str:
    """Per model and round, over its chains' seeds: Table I's columns and each guard setting's Table II cells from
    ``<flown>_on`` / ``<flown>_off`` (the mean of the seeds' flown-through means; failures over all their trials)."""
    groups: dict[tuple[str, int], list[str]] = {}
    for rounds in _runs(out).values():
        for r, name in rounds:
            groups.setdefault((RUN.match(name)["model"], r), []).append(name)
    lines = ["| model | round | seeds | " + " | ".join(COLUMNS) + " | Table II, guards on | guards off | flat |",
             "|---" * (len(COLUMNS) + 6) + "|"]
    for (model, r), names in sorted(groups.items()):
        rows = [row for row in (_table1_row(out, n, h_std)[1] for n in names) if row is not None]
        table_1 = [_spread([row[c] for row in rows]) if rows else "n/a" for c in COLUMNS]
        table_2 = []
        for g in ("on", "off"):
            runs = [m for m in (_json(out / f"{flown}_{g}" / n / "metrics.json") for n in names) if m]
            cells = sorted({k.split("/")[1] for m in runs for k in m if k.endswith("/rmse_mean")})
            table_2.append(", ".join(
                f"{c} {_spread([m.get(f'closed_loop/{c}/rmse_mean') for m in runs])} "
                f"({sum(m[f'closed_loop/{c}/failures'] for m in runs)}/"
                f"{sum(m[f'closed_loop/{c}/trials'] for m in runs)})" for c in cells) or "not flown")
        lines.append(f"| {model} | {r} | {len(names)} | " + " | ".join(table_1 + table_2) + f" | {_flat(out, names)} |")
    return "\n".join(lines)


def flights(out: Path) -> str:
    lines = ["| chain | round | on-policy flights added (each round's model flew them) |", "|---|---|---|"]
    for chain, rounds in _runs(out).items():
        for r, name in rounds:
            p = out / "data" / f"{name}.txt"
            if p.is_file():
                added = [ln for ln in p.read_text().splitlines() if ln.startswith(f"round {r} flight")]
                keys = [ln.split()[1] for ln in p.read_text().splitlines() if ln.startswith("key")]
                lines.append(f"| {chain} | {r} | key {keys[0] if keys else '?'}: "
                             + "; ".join(ln.split(": ", 1)[1].replace("|", "/") for ln in added) + " |")
    return "\n".join(lines)


def slopes(out: Path) -> str:
    lines = []
    for rounds in _runs(out).values():
        for _, name in rounds:
            p = out / "slopes" / f"{name}.txt"
            if not p.is_file():
                continue
            text = p.read_text().splitlines()
            if not lines:
                lines += [ln for ln in text if ln.strip().startswith("model")][:1]
            lines += [ln for ln in text if ln.startswith(name[:20]) or ln.startswith("predictor")]
            phys = [ln for ln in text if ln.startswith("physics")]
    return "\n".join(lines + (phys if lines else []))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--reference", required=True, help="a PID-trained run's predictor: the Table I scale")
    a = ap.parse_args(argv)
    from aermani.runtime.batch import BatchPredictor

    h_std = np.asarray(BatchPredictor(a.reference).h_std, dtype=float).reshape(-1)
    print("Table I (normalized RMSE of H_t on the PID training set's H std)\n\n" + table1(a.out, h_std))
    print("\nTable II, reduced (position RMSE [m], mean over the trials flown through)\n\n" + table2(a.out))
    print("\nOver training seeds (mean ± std; Table II failures/trials)\n\n" + by_model(a.out, h_std))
    if any(a.out.glob("table2_*/*/metrics.json")):  # experiments/onpolicy_rounds.sh's full Table II, where flown
        print("\nOver training seeds, the full Table II (4 cells x 5 trials)\n\n" + by_model(a.out, h_std, "table2"))
    print("\nOn-policy flights\n\n" + flights(a.out))
    print("\nSlopes dH/dtau_(t-1), diagonal (experiments/feedback_path.py)\n\n```\n" + slopes(a.out) + "\n```")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
