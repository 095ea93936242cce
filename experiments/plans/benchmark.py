"""The benchmark behind Tables I and II on simulated flights: every model of the zoo trained with several seeds under
the budget rule (plans/zoo.py), each run scored open loop (validation flight, events flight, controller-shift
flight) and closed loop (4 cells x --trials trials, the same trial seeds for every method), the controller alone
with and without integral action, the oracle rows (the MLP and the unconditioned diffusion model given the true
payload mass and attached flag; open loop only), then the tables over training seeds.

    python -m experiments.plans.benchmark              search learning rates, train + score every run, tables
    python -m experiments.plans.benchmark tables       only redraw the tables from what is there
    python -m experiments.plans.benchmark --seeds 0 1 2 --slow-seeds 0 1 2 --steps 3000 --max-steps 50000 \\
        --trials 5 --jobs 2 --lr-steps 1000 --lr-factors 1 3 10 --out outputs/benchmark [--dry-run]

--out holds lr_search/, train/, open_loop/ and closed_loop/ (a folder per run, <model>_s<seed>, its log beside it),
locks/, lr_choice.txt and budgets.txt; --results-dir gets lr_search.md, benchmark_tables.md (tables.py) and
benchmark_summary.md (the README's table, with each model's training steps). Rerunning resumes (orchestrator.py:
its skip rule, its locks); the exit status is 1 if any step failed.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from aermani.atomic_files import write_text

from .. import RESULTS, ROOT, tables
from ..orchestrator import Job, Step, python, run, say, show
from .flags import Parser, check
from .zoo import (ORACLE, ZOO, add_flags, check_flags, log_of, lr_search_jobs, scored_artifact, train_step, trained,
                  work_off)

TASK = "benchmark"
CONTROLLER_ALONE = {"none": ("model=none",), "asmc_integral": ("model=none", "controller=asmc_integral")}
# The regime given outright (the true payload mass and attached flag in every frame): what knowing the regime is
# worth in Table I. An oracle model cannot fly (no flight measures them), so these rows have no closed loop.
ORACLE_INPUTS = "data.oracle_inputs=[payload_mass,attached]"
ORACLES = {f"{ORACLE}diffusion": ("model=diffusion", ORACLE_INPUTS), f"{ORACLE}mlp": ("model=mlp", ORACLE_INPUTS)}
ROWS = {**CONTROLLER_ALONE, **ZOO, **ORACLES}


def parse_args(argv=None):
    ap = Parser(prog="python -m experiments.plans.benchmark", description=__doc__.split("\n\n")[0])
    add_flags(ap, ROWS, ROOT / "outputs" / "benchmark", steps=3000, max_steps=50000, val_every=250, lr_steps=1000)
    ap.add_argument("--trials", type=int, default=5, help="closed-loop trials per cell and run")
    ap.add_argument("--results-dir", type=Path, default=RESULTS, help="where the pages go")
    a = ap.parse_args(argv)
    check_flags(ap, a)
    check(ap, a.trials >= 1, "--trials", a.trials, "must be >= 1")
    a.results_dir = a.results_dir.absolute()
    return a


def _log(name: str) -> tuple[str, ...]:
    return ("task_name=benchmark", f"run_name={name}", "logger=default", "logger.wandb.group=benchmark")


def _closed_loop(a, name: str, command: tuple[str, ...], predictor: Path | None) -> Step:
    """evaluate.py eval=closed_loop into closed_loop/<name>: done when scored with --trials after the predictor."""
    folder = a.out / "closed_loop" / name
    command = python("evaluate.py", *command, "eval=closed_loop", f"eval.trials={a.trials}", "eval.workers=1",
                     "eval.plots=false", *_log(name), f"hydra.run.dir={folder}", *a.override)
    return Step("closed_loop", command, log_of(folder), folder / "metrics.json", newer_than=predictor,
                at_least=(("closed_loop/trials", a.trials),), needs="train" if predictor else None)


def jobs(a, rates: dict[str, str], budgets: dict[str, int]) -> list[Job]:
    """The controller alone (closed loop only), then per seed every row: train, open loop, closed loop; seeds outer,
    so the first seeds finish first."""
    out = [Job(name, (_closed_loop(a, name, overrides, None),), name) for name, overrides in CONTROLLER_ALONE.items()
           if name in a.models]
    for seed in a.seeds:
        for name, overrides in {**ZOO, **ORACLES}.items():
            if not trained(a, name, seed):
                continue
            run_name = f"{name}_s{seed}"
            folder = a.out / "train" / run_name
            train = train_step(a, name, overrides, seed, folder, rates, budgets, (), _log(run_name))
            predictor = scored_artifact(train, folder)
            scored = a.out / "open_loop" / run_name
            oracle = (ORACLE_INPUTS,) if name in ORACLES else ()
            open_loop = Step("open_loop", python("evaluate.py", "eval=open_loop", f"ckpt_path={predictor}", *oracle,
                                                 "eval.n_samples=16", *_log(run_name), f"hydra.run.dir={scored}",
                                                 *a.override),
                             log_of(scored), scored / "metrics.json", newer_than=predictor, needs="train")
            steps = (train, open_loop)
            if name not in ORACLES:
                steps += (_closed_loop(a, run_name, (f"ckpt_path={predictor}",), predictor),)
            out.append(Job(run_name, steps, name))
    return out


def write_tables(a) -> None:
    scored, flown = a.out / "open_loop", a.out / "closed_loop"
    pages = {"benchmark_tables.md": tables.page(scored, flown),
             "benchmark_summary.md": tables.summary(scored, flown, a.out / "train")}  # the README's headline table
    for name, text in pages.items():
        say(f"wrote {write_text(a.results_dir / name, text)}")


def main(argv=None) -> int:
    a = parse_args(argv)
    start, failed = time.monotonic(), []
    if a.stage == "all":
        data = [Job("data", (Step("generate", python("-m", "aermani.data.generate", *a.override),
                                  a.out / "generate.log"),))]
        if a.dry_run:
            show(data)
        elif run(data, 1, a.out / "locks"):
            return 1
        failed = work_off(a, lr_search_jobs(a, TASK), a.results_dir / "lr_search.md",
                          lambda rates, budgets: jobs(a, rates, budgets), a.out / "train")
    if a.dry_run:
        return 0
    write_tables(a)
    say(f"benchmark ({a.stage}): {time.monotonic() - start:.0f} s"
        + (f", {len(failed)} failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
