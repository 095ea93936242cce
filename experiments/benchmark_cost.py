"""Where a benchmark's time goes: the per-stage breakdown of one or more runs of the benchmark plan (or of the
shell runner it replaced, benchmark.sh: both print one "<step> <run>: <seconds> s" line per step), side by side,
with each stage's ratio to the first run (the baseline).

    python -m experiments.benchmark_cost before=outputs/old.log after=outputs/new.log [--wall before=8100 after=2400]

Stages: the data generation, the learning-rate search, the training of each model (every seed and budget), Table
I (the open-loop scorings) and Table II (the closed-loop flights, the controller alone included); "steps" is the
sum of the step times (with two jobs at once about twice the wall), --wall the run's measured wall time in seconds.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections import defaultdict
from pathlib import Path

from aermani.eval.metrics import markdown_table

from .runs import method_of

# "train mlp_s0 to 3000 steps: 95 s", "train lr_mlp_lr0.01 (lr search): 30 s", "lr search mlp_lr0.01: 30 s",
# "open_loop mlp_s0: 12 s", "closed_loop none: 80 s", "generate data: 30 s"
STEP = re.compile(r"^(?P<step>train|open_loop|closed_loop|lr search|generate) (?P<run>\S+)"
                  r"(?: to \d+ steps| \(lr search\))?: (?P<seconds>\d+) s$")
TABLES = {"open_loop": "Table I (open loop)", "closed_loop": "Table II (closed loop)"}


def stages(log: Path) -> dict[str, float]:
    """stage -> seconds of its steps in the log (a step run twice, e.g. resumed, counts twice)."""
    out: dict[str, float] = defaultdict(float)
    for line in log.read_text(errors="replace").splitlines():
        m = STEP.match(line.strip())
        if m is None:
            continue
        step, run, seconds = m["step"], m["run"], float(m["seconds"])
        if step == "generate":
            stage = "data"
        elif step == "lr search" or run.startswith("lr_"):
            stage = "search"
        elif step == "train":
            stage = f"train {method_of(run)}"
        else:
            stage = TABLES[step]
        out[stage] += seconds
    return dict(out)


def order(names) -> list[str]:
    first = ["data", "search"]
    last = list(TABLES.values())
    return [n for n in first if n in names] + sorted(n for n in names if n not in first + last) + \
        [n for n in last if n in names]


def page(runs: dict[str, dict[str, float]], walls: dict[str, float]) -> str:
    labels = list(runs)
    base = labels[0]
    names = order({n for r in runs.values() for n in r})
    rows = []
    for name in [*names, "steps", *(["wall"] if walls else [])]:
        if name == "steps":
            values = {label: sum(runs[label].values()) for label in labels}
        elif name == "wall":
            values = {label: walls.get(label) for label in labels}
        else:
            values = {label: runs[label].get(name) for label in labels}
        cells = [name]
        for label in labels:
            v = values[label]
            cells.append("" if v is None else f"{v:.0f}")
            if label != base:
                b = values[base]
                cells.append(f"{b / v:.2f}x" if v and b else "")
        rows.append(cells)
    header = ["stage"] + [h for label in labels for h in ([f"{label} [s]"] if label == base
                                                            else [f"{label} [s]", f"{base} / {label}"])]
    return markdown_table(header, rows)


def labelled(pairs: list[str], what: str) -> dict[str, str]:
    out = {}
    for pair in pairs:
        if "=" not in pair:
            raise SystemExit(f"benchmark_cost: {what} {pair!r} is not LABEL=VALUE")
        label, value = pair.split("=", 1)
        out[label] = value
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.benchmark_cost", description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="+", metavar="LABEL=LOG", help="a run's log; the first one is the baseline")
    ap.add_argument("--wall", nargs="*", default=[], metavar="LABEL=SECONDS", help="each run's measured wall time")
    a = ap.parse_args(argv)
    logs = {label: Path(p) for label, p in labelled(a.logs, "log").items()}
    for label, path in logs.items():
        if not path.is_file():
            raise SystemExit(f"benchmark_cost: log {label}={path} is not a file")
    walls = {label: float(v) for label, v in labelled(a.wall, "--wall").items()}
    unknown = sorted(set(walls) - set(logs))
    if unknown:
        raise SystemExit(f"benchmark_cost: --wall names {unknown}, not one of the logs' labels {sorted(logs)}")
    print(page({label: stages(path) for label, path in logs.items()}, walls), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
