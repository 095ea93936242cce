"""What the two benchmarks share (plans/benchmark.py on simulated flights, plans/real_nanobench.py on real ones): the
zoo's rows, their flags, the learning-rate search, the training step and the budget rule.

The protocol: each model with an optimizer is first trained at its config's lr times each of --lr-factors (seed 0,
--lr-steps steps, the training set's held-out windows, never a benchmark flight) and takes the rate with the lowest
final val/rmse_norm (lr_choice.py; --out/lr_choice.txt records them). Then every run trains --steps optimizer steps
at batch 256 (closed-form models are fitted on every training window), validating every --val-every steps; a model
whose seed-mean learning curve has not flattened (< 2% better over its last third: learning_curves.py) gets its
budget doubled, up to --max-steps (--out/budgets.txt), its runs continue from their last.ckpt (a constant learning
rate, so that is the longer run), until its curve is flat or at the cap; then its runs are scored. gp and gpt2, the
slowest to train and to fly, train with --slow-seeds only.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from aermani.conventions import RUN_ARTIFACT, run_artifact

from .. import lr_choice
from ..learning_curves import raise_budgets, read_budgets
from ..orchestrator import Job, Scheduler, Step, python, say, show
from .flags import Parser, check, check_choices, check_seeds

# name -> train.py overrides
ZOO = {"regime_diffusion": ("model=regime_diffusion",), "diffusion": ("model=diffusion",), "mlp": ("model=mlp",),
       "linear_frame": ("model=linear",), "linear_window": ("model=linear", "model.config.inputs=window"),
       "sysid": ("model=sysid",), "gp": ("model=gp",), "gpt2": ("model=gpt2",)}
CLOSED_FORM = ("linear_frame", "linear_window", "sysid")  # fitted: no optimizer steps, no learning curve
TUNED = ("regime_diffusion", "diffusion", "mlp", "gp", "gpt2")  # the models with an optimizer: their lr is searched
SLOW = ("gp", "gpt2")
ORACLE = "oracle_"  # a row that is a zoo model given more inputs; it takes that model's learning rate
SEARCHED = "<the searched rate>"  # a dry run's learning rate before the search has run


def add_flags(ap: Parser, rows, out: Path, steps: int, max_steps: int, val_every: int, lr_steps: int) -> None:
    """The flags both benchmarks take, with this benchmark's defaults."""
    ap.add_argument("stage", nargs="?", default="all",
                    help="all (default): search, train, score, tables (resumable); tables: only redraw the tables")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    ap.add_argument("--slow-seeds", type=int, nargs="*",
                    help=f"the training seeds of {' and '.join(SLOW)} (default: --seeds; none given: not run)")
    ap.add_argument("--models", nargs="+", default=list(rows), help=f"rows to run, of {' '.join(rows)}")
    ap.add_argument("--steps", type=int, default=steps, help="the first training budget (optimizer steps)")
    ap.add_argument("--max-steps", type=int, default=max_steps, help="the budget rule's cap")
    ap.add_argument("--val-every", type=int, default=val_every, help="trainer.val_check_interval (the curve's points)")
    ap.add_argument("--lr-steps", type=int, default=lr_steps, help="training steps of a learning-rate search run")
    ap.add_argument("--lr-factors", type=float, nargs="+", default=[1, 3, 10],
                    help="the search's rates: each model's config lr times each of these")
    ap.add_argument("--jobs", type=int, default=2, help="runs at once, one torch thread each")
    ap.add_argument("--out", type=Path, default=out, help="where the runs go (resumed from what is there)")
    ap.add_argument("--override", nargs="*", default=[], metavar="KEY=VALUE",
                    help="Hydra overrides appended to every train.py and evaluate.py command")
    ap.add_argument("--dry-run", action="store_true", help="print the commands that would run now, run nothing")


def check_flags(ap: Parser, a) -> None:
    """Refuse a bad value of the shared flags before any work; fill in the defaults that depend on others."""
    check_choices(ap, "stage", [a.stage], ("all", "tables"))
    check_seeds(ap, "--seeds", a.seeds)
    a.slow_seeds = a.seeds if a.slow_seeds is None else a.slow_seeds
    check_seeds(ap, "--slow-seeds", a.slow_seeds)
    check(ap, set(a.slow_seeds) <= set(a.seeds), "--slow-seeds", a.slow_seeds,
          f"each must be one of --seeds ({' '.join(map(str, a.seeds))})")
    check_choices(ap, "--models", a.models, ap.get_default("models"))
    for flag in ("steps", "val_every", "lr_steps", "jobs"):
        check(ap, getattr(a, flag) >= 1, f"--{flag.replace('_', '-')}", getattr(a, flag), "must be >= 1")
    check(ap, a.max_steps >= a.steps, "--max-steps", a.max_steps, f"must be >= --steps ({a.steps})")
    check(ap, all(f > 0 for f in a.lr_factors), "--lr-factors", a.lr_factors, "each must be > 0")
    bad = [o for o in a.override if "=" not in o]
    check(ap, not bad, "--override", bad, "give Hydra overrides KEY=VALUE")
    a.out = a.out.absolute()


def trained(a, name: str, seed: int) -> bool:
    """Whether this row trains at this seed: a chosen row; the slow ones at --slow-seeds only."""
    return name in a.models and (name not in SLOW or seed in a.slow_seeds)


@cache
def config_lr(overrides: tuple[str, ...]) -> float:
    """The learning rate train.py's config gives these overrides."""
    from hydra import compose, initialize_config_dir

    from aermani.config_files import CONF_DIR

    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        return float(compose("train", overrides=list(overrides)).model.optimizer.lr)


def log_of(folder: Path) -> Path:
    """A step's log beside its run folder: <folder>.log."""
    return folder.parent / f"{folder.name}.log"


def lr_search_jobs(a, task: str, data: tuple[str, ...] = ()) -> list[Job]:
    """One job per (tuned model, rate): seed 0, --lr-steps steps, into --out/lr_search/<model>_lr<rate>."""
    jobs = []
    for name in TUNED:
        if not any(trained(a, row, seed) for row in (name, ORACLE + name) for seed in a.seeds):
            continue  # not run at all: nothing to tune
        base = config_lr(ZOO[name])
        for factor in a.lr_factors:
            lr = f"{base * factor:g}"
            run_name = f"{name}_lr{lr}"
            folder = a.out / "lr_search" / run_name
            command = python("train.py", *ZOO[name], f"model.optimizer.lr={lr}", *data, "seed=0", "threads=1",
                             f"trainer.max_steps={a.lr_steps}", f"trainer.val_check_interval={a.val_every}",
                             f"task_name={task}", f"run_name=lr_{run_name}", "logger=csv", f"hydra.run.dir={folder}",
                             *a.override)
            jobs.append(Job(f"lr_{run_name}", (Step("train", command, log_of(folder), folder / "metrics.json",
                                                    at_least=(("train/steps", a.lr_steps),), note="(lr search)"),),
                            row=name))
    return jobs


def chosen_rates(a, table: Path | None) -> dict[str, str]:
    """model -> the search's rate (as train.py gets it); with ``table``, also write lr_choice.txt and the search's
    Markdown table and print the choice."""
    folder = a.out / "lr_search"
    found = lr_choice.scores(folder) if folder.is_dir() else {}
    rates = {model: f"{lr_choice.choose(by_lr):g}" for model, by_lr in found.items()}
    if table is not None:
        from aermani.atomic_files import write_text

        write_text(a.out / "lr_choice.txt", "".join(f"{m} {lr}\n" for m, lr in rates.items()))
        write_text(table, lr_choice.table(found))
        say("".join(f"{m} {lr}\n" for m, lr in rates.items()).rstrip("\n") or "no learning-rate search run finished")
    return rates


def rate_of(name: str, rates: dict[str, str]) -> tuple[str, ...]:
    """The override that trains this row at its model's searched rate (nothing for a closed-form model)."""
    model = name.removeprefix(ORACLE)
    return (f"model.optimizer.lr={rates[model]}",) if model in rates else ()


def train_step(a, name: str, overrides: tuple[str, ...], seed: int, folder: Path, rates: dict, budgets: dict,
               data: tuple[str, ...], log: tuple[str, ...]) -> Step:
    """Training a row (its train.py ``overrides``) at its budget: done when its metrics.json reports at least that
    many steps (a closed-form fit reports 0), so a raised budget continues the run from its last.ckpt."""
    steps = budgets.get(name, a.steps)
    command = python("train.py", f"seed={seed}", *overrides, *rate_of(name, rates), *data, "threads=1",
                     f"trainer.max_steps={steps}", f"trainer.val_check_interval={a.val_every}", *log,
                     f"hydra.run.dir={folder}", *a.override)
    return Step("train", command, log_of(folder), folder / "metrics.json",
                at_least=(("train/steps", 0 if name in CLOSED_FORM else steps),), note=f"to {steps} steps")


def scored_artifact(train: Step, folder: Path) -> Path:
    """The artifact the run folder holds once ``train`` is done: its run_artifact when it is done already, else the
    predictor folder training writes (a run of an older format that trains on replaces its predictor.pt with one)."""
    return run_artifact(folder) if train.done() else folder / RUN_ARTIFACT


def _training_priority(row: str) -> int:
    """The queue's order: the slow rows' training (the long pole) before the others' (1), scoring last (0)."""
    return 2 if row.removeprefix(ORACLE) in SLOW else 1


def _training_only(job: Job) -> Job:
    """The job's training step alone (none for a job that does not train: the controller alone)."""
    return Job(job.name, tuple(step for step in job.steps if step.name == "train"), job.row)


def work_off(a, lr_jobs: list[Job], table: Path, jobs, curves: Path) -> list[str]:
    """The protocol: the search, the choice, every job (``jobs(rates, budgets)``, each job's ``row`` its zoo row),
    the budget rule over the learning curves under ``curves``; the failed steps. A dry run prints what would run now.

    Scheduled per row, not in rounds: a model's runs train as soon as its own search has chosen its rate; once all
    of a row's runs reach its budget, the budget rule looks at that row's curve alone, and the row either trains on
    (a doubled budget) or is scored, while the other rows go on. So nothing is scored at a budget the rule then
    raises, and no worker waits for the slowest model of a round. Queued work starts in this order: the training of
    the slow rows (the long pole), then the other training, then scoring."""
    budgets_path, locks = a.out / "budgets.txt", a.out / "locks"
    if a.dry_run:
        show(lr_jobs)
        rates = {name: SEARCHED for name in TUNED} | chosen_rates(a, None)
        show(jobs(rates, read_budgets(budgets_path)))
        print(f"then: a model whose learning curve is not flat gets its budget doubled (up to {a.max_steps} steps), "
              "its runs continue and are scored after its last budget")
        return []
    scheduler, rates = Scheduler(a.jobs, locks), {}

    def of_row(row: str) -> list[Job]:
        return [job for job in jobs(rates, read_budgets(budgets_path)) if job.row == row]

    def train(row: str) -> None:
        scheduler.submit([_training_only(job) for job in of_row(row)], lambda: budget_rule(row),
                         _training_priority(row))

    def budget_rule(row: str) -> None:
        raised = curves.is_dir() and raise_budgets(curves, budgets_path, a.steps, a.max_steps, only=(row,))
        if raised:
            say("\n".join(raised))
            train(row)
        else:
            scheduler.submit(of_row(row))  # each job's training is done (skipped): its scoring

    def searched(model: str) -> None:
        rates.update(chosen_rates(a, None))
        for row in rows:
            if row.removeprefix(ORACLE) == model:
                train(row)

    rows = list(dict.fromkeys(job.row for job in jobs({}, read_budgets(budgets_path))))
    searching = list(dict.fromkeys(job.row for job in lr_jobs))
    for model in searching:
        scheduler.submit([job for job in lr_jobs if job.row == model], lambda m=model: searched(m),
                         _training_priority(model))
    for row in rows:
        if row.removeprefix(ORACLE) not in searching:
            train(row)
    failed = scheduler.wait()
    chosen_rates(a, table)
    return list(dict.fromkeys(failed))  # a step that failed in several rounds, once
