"""A multirun's summary: one row per job (number, overrides, headline metrics) in ``summary.md`` and
``summary.csv`` in the sweep folder, written when the sweep ends and its path printed.

A Hydra callback (conf/hydra/default.yaml ``callbacks``): ``on_multirun_end`` runs in the launching process under
every launcher (basic, local_parallel, slurm), after the jobs, so it reads what they left on disk: each job's
``.hydra/overrides.yaml`` and ``metrics.json``. A job that wrote no metrics (failed, interrupted) keeps its row
with empty scores."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import yaml
from hydra.experimental.callback import Callback

from aermani.atomic_files import atomic_write
from aermani.eval.metrics import markdown_table

# Shown when any job has them, in this order; a closed-loop job adds its cells' position RMSE.
HEADLINE = ("val/rmse_norm", "open_loop/rmse_norm", "open_loop_events_post/rmse_norm", "train/steps",
            "train/wall_s", "closed_loop/failures", "closed_loop/wall_s")


def _job_rows(sweep_dir: Path) -> list[dict]:
    rows = []
    for overrides in sorted(sweep_dir.glob("*/.hydra/overrides.yaml")):
        job = overrides.parent.parent
        metrics_file = job / "metrics.json"
        try:
            metrics = json.loads(metrics_file.read_text()) if metrics_file.is_file() else {}
        except (OSError, json.JSONDecodeError):
            metrics = {}
        rows.append({"job": _number(job), "folder": job.name, "metrics": metrics,
                     "overrides": " ".join(yaml.safe_load(overrides.read_text()) or [])})
    return sorted(rows, key=lambda r: (r["job"], r["folder"]))


def _number(job: Path) -> float:
    """hydra.job.num from the job's .hydra/hydra.yaml (plain YAML: Hydra writes it with its interpolations)."""
    try:
        num = yaml.safe_load((job / ".hydra" / "hydra.yaml").read_text())["hydra"]["job"]["num"]
        return int(num)
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
        return math.inf


def _columns(rows: list[dict]) -> list[str]:
    seen = {k for r in rows for k in r["metrics"]}
    cells = sorted(k for k in seen if k.startswith("closed_loop/") and k.endswith("/rmse_mean"))
    return [k for k in HEADLINE if k in seen] + cells


def write_summary(sweep_dir: Path) -> Path | None:
    """summary.md and summary.csv in ``sweep_dir``; returns the Markdown file's path (None: no job folders)."""
    sweep_dir = Path(sweep_dir)
    rows = _job_rows(sweep_dir)
    if not rows:
        return None
    columns = _columns(rows)
    head = [[r["job"] if r["job"] != math.inf else "", r["folder"], r["overrides"]] for r in rows]
    table = [[j, f, f"`{o}`" if o else ""] + [r["metrics"].get(k, "") for k in columns]
             for (j, f, o), r in zip(head, rows)]
    md = sweep_dir / "summary.md"
    with atomic_write(md) as tmp:
        Path(tmp).write_text(f"# {sweep_dir.name}: {len(rows)} jobs\n\n" +
                             markdown_table(["job", "folder", "overrides", *columns], table))
    with atomic_write(sweep_dir / "summary.csv") as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["job", "folder", "overrides", *columns])
        w.writerows([h + [r["metrics"].get(k, "") for k in columns] for h, r in zip(head, rows)])
    return md


class SweepSummary(Callback):
    def on_multirun_end(self, config, **kwargs) -> None:
        path = write_summary(Path(config.hydra.sweep.dir))
        if path is not None:
            print(f"sweep summary: {path} (and summary.csv beside it)", flush=True)
