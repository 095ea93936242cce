"""What a run folder holds, read the one way every reader here reads it: its metrics.json, its learning curves
(CSV logs, or TensorBoard's event files where a run has no CSV), and the `<method>_s<seed>` name that marks one
training seed of a method."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

SEEDED = re.compile(r"^(?P<name>.+)_s(?P<seed>\d+)$")
CURVES = ("train/loss", "val/rmse_norm")


class UnreadableMetrics(SystemExit):
    """A metrics.json that is there but is not a JSON object: one line naming it (a SystemExit, so a command line
    stops on it with that line; the orchestrator's skip rule catches it and redoes the step)."""


def read_metrics(path: Path) -> dict:
    """The metrics.json of a run (its folder, or a path ending in .json); {} when there is none."""
    path = Path(path)
    path = path if path.suffix == ".json" else path / "metrics.json"
    try:
        text = path.read_text()
    except FileNotFoundError:
        return {}
    except OSError as exc:
        raise UnreadableMetrics(f"{path} cannot be read ({exc.strerror})") from None
    try:
        metrics = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UnreadableMetrics(f"{path} is not valid JSON ({exc}); rerun the step that writes it") from None
    if not isinstance(metrics, dict):
        raise UnreadableMetrics(f"{path} holds a {type(metrics).__name__}, not a JSON object of metrics; rerun the "
                                "step that writes it")
    return metrics


def method_of(folder_name: str) -> str:
    """The method a run folder belongs to: `mlp_s2` -> `mlp`; a name without a seed is its own method."""
    m = SEEDED.match(folder_name)
    return m["name"] if m else folder_name


def csv_curves(path: Path) -> dict[str, list[tuple[int, float]]]:
    """{metric: [(step, value)]} from a Lightning CSVLogger file (rows hold only the metrics logged at that step)."""
    out: dict[str, list] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            for k in CURVES:
                if row.get(k) not in (None, ""):
                    out.setdefault(k, []).append((int(row["step"]), float(row[k])))
    return out


def tensorboard_curves(folder: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out: dict[str, list] = {}
    for events in sorted(folder.rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events))
        acc.Reload()
        for k in CURVES:
            if k in acc.Tags().get("scalars", []):
                out.setdefault(k, []).extend((e.step, e.value) for e in acc.Scalars(k))
    return out


def run_curves(run: Path) -> dict[str, list[tuple[int, float]]]:
    """A resumed run's CSV curve is in segments, metrics.0.csv, metrics.1.csv, ... then metrics.csv (training.resume
    moves each aside); a step logged twice (logged after the checkpoint it resumed from) keeps its later value."""
    folder = run / "csv"
    segments = sorted(folder.glob("metrics.*.csv"), key=lambda p: int(p.suffixes[0][1:]))
    segments += [folder / "metrics.csv"] if (folder / "metrics.csv").is_file() else []
    if segments:
        joined: dict[str, dict[int, float]] = {}
        for path in segments:
            for k, points in csv_curves(path).items():
                joined.setdefault(k, {}).update(points)
        return {k: sorted(points.items()) for k, points in joined.items()}
    return tensorboard_curves(run / "tensorboard") if (run / "tensorboard").is_dir() else {}
