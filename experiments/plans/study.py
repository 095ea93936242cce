"""The ablation study through the command line only: train every setting with every seed, then evaluate each run
open loop (Table I) and closed loop on one Table II cell, and for the K study time the reverse process.

    python -m experiments.plans.study --study history|steps|embed|all [--steps 3000] [--seeds 0 1 2] [--trials 10]
        [--root outputs/study] [--dry-run] [--override KEY=VALUE ...] [--train-override ...] [--eval-override ...]
        [--open-loop-override ...] [--closed-loop-override ...] [--jobs 1] [--results-dir experiments/results]

Each run lives in <root>/<study>/<setting>_s<seed>/ (train.py's run folder; open_loop/, closed_loop/ and bench/
below it, each step's log beside them). Rerunning the same command skips what is done and resumes what is not
(orchestrator.py's skip rule: a training that reports --steps steps, an evaluation newer than the run's predictor, a
closed loop with --trials trials); settings shared between studies are trained once (study/grid.py) and linked. A
failed step is reported and the rest goes on (a failed training stops only its own run's evaluations); the exit
status is 1 if anything failed. W&B runs (offline) are grouped by study, job_type train or eval, tagged with every
study that uses them; `wandb sync <run>/wandb/offline-run-*` uploads them.
"""

from __future__ import annotations

import json
import os
import shlex
import sys
import time
from pathlib import Path

from aermani.conventions import run_artifact

from .. import RESULTS, ROOT
from ..orchestrator import Job, Step, python, run, say, show
from ..provenance import git_commit, write_json
from ..study.grid import ASMC, DDIM5, PAPER, STUDIES, ZERO, Run, canonical, planned
from .flags import Parser, check, check_choices, check_seeds

CELL = ("eval.payloads_g=[500]", "eval.speeds=[1.0]")  # Table II's hardest cell: 500 g at 1.0 m/s


def _tags(run: Run) -> str:
    """Every study whose plan holds this run's job (W&B tags: a shared run shows on each study's dashboard)."""
    users = [s for s in STUDIES if any(r.identity == run.identity for r in planned([s], [run.seed]))]
    return "[" + ",".join(users) + "]"


def _wandb(run: Run, job_type: str, name: str, commit: str) -> list[str]:
    # ++: add or replace, so the commands keep working if the configs grow these keys
    return ["logger=default", f"logger.wandb.group={run.study}", f"logger.wandb.job_type={job_type}",
            f"run_name={name}", f"++logger.wandb.tags={_tags(run)}", f"++git_commit={commit}"]


def _train(r: Run, a, commit: str) -> Step:
    folder = r.folder(a.root)
    command = python("train.py", *r.train_overrides(), f"trainer.max_steps={a.steps}",
                     f"trainer.val_check_interval={min(500, a.steps)}", f"task_name=study_{r.study}",
                     f"hydra.run.dir={folder}", *_wandb(r, "train", r.name, commit), *a.override, *a.train_override)
    return Step("train", command, folder / "train.log", folder / "metrics.json", at_least=(("train/steps", a.steps),))


def _evaluate(r: Run, a, commit: str, kind: str, folder: str | None = None, sampler: tuple[str, ...] = ()) -> Step:
    """evaluate.py eval=<kind> into <run>/<folder> (default: the kind's name), the sampler overrides added."""
    folder = folder or kind
    run_dir = r.folder(a.root)
    predictor = None if r.model == "none" else run_artifact(run_dir)
    model = ["model=none"] if predictor is None else [f"ckpt_path={predictor}"]
    cell = [*CELL, f"eval.trials={a.trials}"] if kind == "closed_loop" else []
    # evaluate.py logs metrics only: the W&B run's config says what was evaluated
    wb_config = (f"++logger.wandb.config={{git_commit:{commit},study:{r.study},setting:{r.setting},"
                 f"seed:{r.seed},model:{r.model},eval:{folder},trials:{a.trials if cell else 0}}}")
    command = python("evaluate.py", f"eval={kind}", *model, f"seed={r.seed}", *cell, *sampler,
                     f"task_name=study_{r.study}", f"hydra.run.dir={run_dir / folder}",
                     *_wandb(r, "eval", f"{r.name}_{folder}", commit), wb_config, *a.override, *a.eval_override,
                     *(a.open_loop_override if kind == "open_loop" else a.closed_loop_override))
    return Step(folder, command, run_dir / f"{folder}.log", run_dir / folder / "metrics.json", newer_than=predictor,
                at_least=(("closed_loop/trials", a.trials),) if cell else (),
                needs=None if predictor is None else "train")


def _bench(r: Run, a) -> Step:
    run_dir = r.folder(a.root)
    out = run_dir / "bench" / "latency.jsonl"
    command = python("-m", "experiments.bench_inference", "--checkpoint", str(run_artifact(run_dir)),
                     "--backends", a.bench_backends, "--calls", str(a.bench_calls), "--ref-calls",
                     str(max(10, a.bench_calls // 4)), "--threads", "1", "--jsonl", str(out))
    return Step("bench", command, run_dir / "bench.log", out, newer_than=run_artifact(run_dir), needs="train")


def job(r: Run, a, commit: str, timed: bool) -> Job:
    """A canonical run's steps: train, open loop, closed loop (the controller alone: closed loop only); timed (the
    K study) also the latency and the DDIM-5 scoring of the same checkpoint."""
    steps = [] if r.model == "none" else [_train(r, a, commit), _evaluate(r, a, commit, "open_loop")]
    steps.append(_evaluate(r, a, commit, "closed_loop"))
    if timed and r.model != "none":
        steps += [_bench(r, a), _evaluate(r, a, commit, "open_loop", DDIM5.folder, DDIM5.overrides)]
    return Job(f"{r.study}_{r.name}", tuple(steps))


def _link(r: Run, target: Run, root: Path, dry: bool) -> str:
    here, there = r.folder(root), target.folder(root)
    rel = os.path.relpath(there, here.parent)
    if not dry and not here.exists():
        here.parent.mkdir(parents=True, exist_ok=True)
        here.symlink_to(rel, target_is_directory=True)
    return f"[link] {here} -> {rel}"


def report(a, studies: list[str]) -> Job:
    """The pages after the runs: each study's table and figure, its dashboard PNG, and the paper's figures from the
    first seed's paper-point run, no-encoder run and controller-alone flight."""
    out, steps = a.results_dir, []
    for s in studies:
        steps.append(Step(f"aggregate_{s}", python("-m", "experiments.study.aggregate", str(a.root / s), "--out-dir",
                                                   str(out), "--latency-path", a.bench_backends.split(",")[0],
                                                   "--wandb"),  # the page, table and figures as media of a W&B run
                          a.root / f"aggregate_{s}.log"))
        steps.append(Step(f"dashboard_{s}", python("-m", "experiments.study.dashboard", str(a.root / s), "--out",
                                                   str(out / f"dashboard_{s}.png")), a.root / f"dashboard_{s}.log"))
    first = {r.setting: canonical(r).folder(a.root) for r in planned(studies[:1], a.seeds[:1])}
    paper_point = {f"{symbol}{value}" for symbol, value in PAPER.items()}
    paper = next(folder for setting, folder in first.items() if setting in paper_point)
    steps.append(Step("figures", python("-m", "experiments.study.figures", "all", "--regime",
                                        str(run_artifact(paper)), "--plain", str(run_artifact(first[ZERO])),
                                        "--closed-loop", str(paper / "closed_loop"), str(first[ASMC] / "closed_loop"),
                                        "--labels", "regime diffusion", "ASMC alone", "--out-dir",
                                        str(out / "figures")),
                      a.root / "figures.log"))
    return Job("report", tuple(steps))


def parse_args(argv=None):
    ap = Parser(prog="python -m experiments.plans.study", description=__doc__.split("\n\n")[0])
    ap.add_argument("--study", required=True, help=f"one of {' '.join(STUDIES)} or all")
    ap.add_argument("--steps", type=int, default=3000, help="training steps per run (the paper: 50000)")
    ap.add_argument("--seeds", type=int, nargs="+", help="default: the seeds its experiment config sweeps")
    ap.add_argument("--trials", type=int, default=10, help="closed-loop trials on the 500 g, 1.0 m/s cell")
    ap.add_argument("--root", type=Path, default=ROOT / "outputs" / "study")
    ap.add_argument("--dry-run", action="store_true", help="print the planned commands and exit")
    ap.add_argument("--override", nargs="*", default=[], help="Hydra overrides for train.py and evaluate.py")
    ap.add_argument("--train-override", nargs="*", default=[], help="Hydra overrides for train.py only")
    ap.add_argument("--eval-override", nargs="*", default=[], help="Hydra overrides for evaluate.py only")
    ap.add_argument("--open-loop-override", nargs="*", default=[], help="... for eval=open_loop only")
    ap.add_argument("--closed-loop-override", nargs="*", default=[], help="... for eval=closed_loop only")
    ap.add_argument("--bench-backends", default="eager", help="bench_inference.py --backends for the K study")
    ap.add_argument("--bench-calls", type=int, default=200)
    ap.add_argument("--jobs", type=int, default=1, help="runs at once, one torch thread each; the K study's "
                    "latencies are then measured beside another job")
    ap.add_argument("--results-dir", type=Path, default=RESULTS,
                    help="where the pages go (aggregate.py, dashboard.py, figures.py)")
    ap.add_argument("--no-report", dest="report", action="store_false", help="runs only, no pages")
    a = ap.parse_args(argv)
    check_choices(ap, "--study", [a.study], [*STUDIES, "all"])
    for name in ("steps", "trials", "bench_calls", "jobs"):
        check(ap, getattr(a, name) >= 1, f"--{name.replace('_', '-')}", getattr(a, name), "must be >= 1")
    a.studies = list(STUDIES) if a.study == "all" else [a.study]
    a.seeds = a.seeds or sorted({seed for name in a.studies for seed in STUDIES[name].seeds})
    check_seeds(ap, "--seeds", a.seeds)
    a.root, a.results_dir = a.root.absolute(), a.results_dir.absolute()
    return a


def main(argv=None) -> int:
    a = parse_args(argv)
    commit = git_commit(ROOT)
    runs = planned(a.studies, a.seeds)
    jobs = {}  # canonical identity -> (canonical run, timed)
    for r in runs:
        c = canonical(r)
        jobs[c.identity] = (c, jobs.get(c.identity, (c, False))[1] or r.study == "steps")
    work = [job(c, a, commit, timed) for c, timed in jobs.values()]
    links = [(r, canonical(r)) for r in runs if canonical(r) != r]
    pages = [report(a, a.studies)] if a.report else []
    start = time.time()
    if a.dry_run:
        show(work)
        for r, c in links:
            print(_link(r, c, a.root, dry=True))
        show(pages)
        print(f"{len(jobs)} runs ({len(runs)} planned, {len(runs) - len(jobs)} shared)")
        return 0
    command = shlex.join(["python", "-m", "experiments.plans.study", *(sys.argv[1:] if argv is None else argv)])
    for s in a.studies:
        write_json(a.root / s / "study.json", {"command": command, "commit": commit, "steps": a.steps,
                                               "seeds": a.seeds, "trials": a.trials, "started_unix": start})
    failed = run(work, a.jobs, a.root / "locks")
    for r, c in links:
        say(_link(r, c, a.root, dry=False))
    failed += run(pages, 1, a.root / "locks")
    say(f"{len(jobs)} runs ({len(runs)} planned, {len(runs) - len(jobs)} shared), {time.time() - start:.0f} s"
        + (f", {len(failed)} failed: {failed}" if failed else ""))
    for s in a.studies:
        meta = json.loads((a.root / s / "study.json").read_text())
        write_json(a.root / s / "study.json", {**meta, "wall_s": time.time() - start, "failed": failed})
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
