"""Table I on real flights: the NanoBench Crazyflie logs (data=nanobench), every model of the zoo, both linear floors
and the oracle-regime rows, on the by-flight splits (data/nanobench_splits.py), several training seeds each.

    python -m experiments.plans.real_nanobench --data <your copy of the NanoBench release>     search, train, tables
    python -m experiments.plans.real_nanobench --data ... tables                               only redraw the tables
    python -m experiments.plans.real_nanobench --data ... --splits path speed controller battery --seeds 0 1 2 \\
        --slow-seeds 0 1 2 --steps 600 --max-steps 2400 --val-every 100 --jobs 2 --lr-steps 300 --lr-factors 1 3 10 \\
        --eval-stride 5 --out outputs/real_nanobench [--dry-run]

The protocol of plans/benchmark.py at the size of this data (plans/zoo.py; about 130k airborne samples in all), with
the learning rate and the budget chosen on the first split's validation flights only (training flights held out
whole), so no test flight of any split decides anything. Oracle rows: the unconditioned diffusion model and the MLP
given the true battery voltage as one more frame input (data.oracle_inputs=[vbat]), at their model's rate. Scores:
evaluate.py eval=open_loop on each split's test flights, probabilistic models on the mean of 16 draws, CRPS beside
it, every --eval-stride-th window (windows 10 ms apart share 10 of their 11 frames). The closed-form fits (linear,
sysid) are deterministic given the data and run on the first seed only. --out holds <split>/train/ and
<split>/open_loop/ (a folder per run), lr_search/, lr_choice.txt, lr_search.md, budgets.txt and table_<split>.md
(tables.py; experiments/real_nanobench_tables.py draws the pages from these folders). Rerunning resumes; the exit
status is 1 if any step failed.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from aermani.atomic_files import write_text
from aermani.data.nanobench_splits import NAMES

from .. import ROOT, tables
from ..orchestrator import Job, Step, python, say
from .flags import Parser, check, check_choices
from .zoo import (CLOSED_FORM, ORACLE, ZOO, add_flags, check_flags, log_of, lr_search_jobs, scored_artifact,
                  train_step, trained, work_off)

TASK = "real_nanobench"
ORACLE_INPUTS = "data.oracle_inputs=[vbat]"
ROWS = {**ZOO, f"{ORACLE}diffusion": ("model=diffusion", ORACLE_INPUTS), f"{ORACLE}mlp": ("model=mlp", ORACLE_INPUTS)}


def parse_args(argv=None):
    ap = Parser(prog="python -m experiments.plans.real_nanobench", description=__doc__.split("\n\n")[0])
    add_flags(ap, ROWS, ROOT / "outputs" / "real_nanobench", steps=600, max_steps=2400, val_every=100, lr_steps=300)
    ap.add_argument("--data", type=Path, required=True,
                    help="a folder holding the NanoBench logs (*.csv or *.csv.gz with their *_metadata.yaml)")
    ap.add_argument("--splits", nargs="+", default=list(NAMES), help="the first one chooses rates and budgets")
    ap.add_argument("--eval-stride", type=int, default=5, help="score every n-th test window")
    a = ap.parse_args(argv)
    check_flags(ap, a)
    check_choices(ap, "--splits", a.splits, NAMES)
    check(ap, a.eval_stride >= 1, "--eval-stride", a.eval_stride, "must be >= 1")
    check(ap, a.data.is_dir() and any(f.name.endswith((".csv", ".csv.gz")) for f in a.data.rglob("*")), "--data",
          a.data, "not a folder of NanoBench logs (no *.csv or *.csv.gz under it)")
    a.data = a.data.absolute()
    return a


def _data(a, split: str) -> tuple[str, ...]:
    return "data=nanobench", f"data.path={a.data}", f"data.split={split}"


def jobs(a, rates: dict[str, str], budgets: dict[str, int]) -> list[Job]:
    """Per split, per seed, every row: train, then open loop on the split's test flights; the first split first."""
    out = []
    for split in a.splits:
        for seed in a.seeds:
            for name, overrides in ROWS.items():
                if not trained(a, name, seed) or (name in CLOSED_FORM and seed != a.seeds[0]):
                    continue
                run_name = f"{split}_{name}_s{seed}"
                log = (f"task_name={TASK}", f"run_name={run_name}", "logger=csv")
                folder = a.out / split / "train" / f"{name}_s{seed}"
                train = train_step(a, name, overrides, seed, folder, rates, budgets, _data(a, split), log)
                predictor, scored = scored_artifact(train, folder), a.out / split / "open_loop" / f"{name}_s{seed}"
                oracle = tuple(o for o in overrides if o.startswith("data.oracle_inputs="))
                command = python("evaluate.py", "eval=open_loop", f"ckpt_path={predictor}", *_data(a, split), *oracle,
                                 "eval.n_samples=16", f"eval.window_stride={a.eval_stride}", *log,
                                 f"hydra.run.dir={scored}", *a.override)
                out.append(Job(run_name, (
                    train,
                    Step("open_loop", command, log_of(scored), scored / "metrics.json", newer_than=predictor,
                         needs="train")), name))
    return out


def main(argv=None) -> int:
    a = parse_args(argv)
    start, failed = time.monotonic(), []
    if a.stage == "all":
        first = a.splits[0]
        failed = work_off(a, lr_search_jobs(a, TASK, _data(a, first)), a.out / "lr_search.md",
                          lambda rates, budgets: jobs(a, rates, budgets), a.out / first / "train")
    if a.dry_run:
        return 0
    for split in a.splits:
        say(f"wrote {write_text(a.out / f'table_{split}.md', tables.page(a.out / split / 'open_loop', None))}")
    say(f"real_nanobench ({a.stage}): {time.monotonic() - start:.0f} s"
        + (f", {len(failed)} failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
