"""Learning curves of the benchmark's runs: val/rmse_norm against step and against wall time, mean over training
seeds, one line per model, and whether each curve has flattened by the end of its budget.

    python -m experiments.learning_curves outputs/benchmark/train [--out experiments/results/learning_curves.png]
    python -m experiments.learning_curves outputs/benchmark/train --raise-budgets outputs/benchmark/budgets.txt \
        --steps 3000 --max-steps 50000

The second form is the benchmark's budget rule (experiments/plans/zoo.py calls raise_budgets): every model whose
runs all reached their budget (budgets.txt, else --steps) and whose curve has not flattened gets the budget doubled,
up to --max-steps; it exits 0 when it raised one (the runs are to be continued), 1 when every curve is flat or at
the cap.

Flattening criterion (fixed before the runs were read): the seed-mean of val/rmse_norm improved by less than 2%
over the last third of the steps (from the validation nearest 2/3 of the budget to the last one).

Wall time of a validation: the run's train/wall_s (metrics.json) times its step over the run's last step, as the
validations are evenly spaced; the seed mean of train/wall_s is the x axis, so it also carries the load the runs
shared the CPU with (the benchmark runs two at once).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from aermani.atomic_files import write_text
from aermani.eval.metrics import markdown_table

from . import RESULTS
from .provenance import pyplot, save_figure
from .runs import SEEDED, method_of, read_metrics, run_curves

FLAT = 0.02


def curves_by_model(train_dir: Path, only: tuple[str, ...] | None = None
                    ) -> dict[str, tuple[list[list[tuple[int, float]]], list[float]]]:
    """model (of ``only``, when given: the other models' runs, perhaps training now, are not read) -> (one
    val/rmse_norm curve [(step, value)] per seed, each seed's train/wall_s); closed-form fits have one point and
    are skipped."""
    out: dict[str, tuple[list, list]] = {}
    for run in sorted(p for p in train_dir.iterdir() if p.is_dir()):
        if only is not None and method_of(run.name) not in only:
            continue
        curve = run_curves(run).get("val/rmse_norm", [])
        metrics = read_metrics(run)
        if SEEDED.match(run.name) and len(curve) > 1 and metrics:
            curves, walls = out.setdefault(method_of(run.name), ([], []))
            curves.append(sorted(curve))
            walls.append(float(metrics["train/wall_s"]))
    return out


def seed_mean(curves: list[list[tuple[int, float]]]) -> tuple[np.ndarray, np.ndarray]:
    """Steps every seed validated at, and the mean value there."""
    steps = sorted(set.intersection(*({s for s, _ in c} for c in curves)))
    values = np.array([[dict(c)[s] for s in steps] for c in curves]).mean(0)
    return np.array(steps), values


def flattening(steps: np.ndarray, values: np.ndarray) -> float:
    """Relative improvement over the last third of the steps (positive: still falling)."""
    ref = values[int(np.argmin(np.abs(steps - steps[-1] * 2 / 3)))]
    return float((ref - values[-1]) / ref)


def read_budgets(budgets_path: Path) -> dict[str, int]:
    """model -> its raised budget, from budgets.txt ("<model> <steps>" lines); {} before any was raised."""
    if not budgets_path.is_file():
        return {}
    return {m: int(n) for m, n in (line.split() for line in budgets_path.read_text().splitlines() if line)}


def raise_budgets(train_dir: Path, budgets_path: Path, steps: int, max_steps: int,
                  only: tuple[str, ...] | None = None) -> list[str]:
    """Double the budget of each unflattened model (of ``only``, when given) whose seeds all reached it (capped at
    max_steps); rewrite budgets_path ("<model> <steps>" lines) and return one line per raised model."""
    budgets = read_budgets(budgets_path)
    raised = []
    for name, (curves, _) in curves_by_model(train_dir, only).items():
        at, values = seed_mean(curves)
        budget = budgets.get(name, steps)
        drop = flattening(at, values)
        if at[-1] >= budget and drop >= FLAT and budget < max_steps:
            budgets[name] = min(2 * budget, max_steps)
            raised.append(f"{name}: {100 * drop:.1f}% over the last third at {budget} steps -> {budgets[name]} steps")
    if raised:
        write_text(budgets_path, "".join(f"{m} {n}\n" for m, n in sorted(budgets.items())))
    return raised


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("train_dir", type=Path)
    ap.add_argument("--out", type=Path, default=RESULTS / "learning_curves.png")
    ap.add_argument("--raise-budgets", type=Path, metavar="BUDGETS_TXT")
    ap.add_argument("--steps", type=int, default=3000, help="the budget of a model budgets.txt does not name")
    ap.add_argument("--max-steps", type=int, default=50000)
    a = ap.parse_args(argv)
    if a.raise_budgets:
        raised = raise_budgets(a.train_dir, a.raise_budgets, a.steps, a.max_steps)
        print("\n".join(raised) or "every learning curve has flattened or reached --max-steps")
        sys.exit(0 if raised else 1)
    plt = pyplot()
    fig, (by_step, by_wall) = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    rows = []
    for name, (curves, walls) in curves_by_model(a.train_dir).items():
        steps, values = seed_mean(curves)
        drop = flattening(steps, values)
        wall = float(np.mean(walls))
        line, = by_step.plot(steps, values, marker=".", label=f"{name} ({len(curves)} seeds)")
        by_wall.plot(steps / steps[-1] * wall, values, marker=".", color=line.get_color())
        rows.append([name, str(len(curves)), str(steps[-1]), f"{wall:.0f}", f"{values[-1]:.3f}", f"{100 * drop:.1f}%",
                     "yes" if drop < FLAT else "no"])
    print(markdown_table(["model", "seeds", "last step", "training wall time [s] (seed mean)",
                          "val/rmse_norm at the end (seed mean)", "improvement over the last third",
                          "flattened (< 2%)"], rows), end="")
    by_step.set_xlabel("training step (batch 256)")
    by_wall.set_xlabel("training wall time [s] (two runs shared the 2 cores)")
    by_step.set_ylabel("val/rmse_norm (held-out segments)")
    by_step.set_yscale("log")
    for ax in (by_step, by_wall):
        ax.grid(alpha=0.3)
    by_step.legend(fontsize=8)
    fig.suptitle("learning curves, mean over training seeds")
    print(f"\nfigure: {save_figure(fig, a.out)}")


if __name__ == "__main__":
    main()
