"""Run an ablation study through the command line only: train every setting with every seed, then evaluate each run
open loop (Table I) and closed loop on one Table II cell, and for the K study time the reverse process.

    python -m experiments.study.run --study history|steps|embed|all [--steps 3000] [--seeds 0 1 2] [--trials 10]
        [--root outputs/study] [--dry-run] [--override KEY=VALUE ...] [--train-override ...] [--eval-override ...]
        [--open-loop-override ...] [--closed-loop-override ...] [--jobs 1] [--results-dir experiments/results]

Each run lives in <root>/<study>/<setting>_s<seed>/ (train.py's run folder; open_loop/, closed_loop/ and bench/
below it). Rerunning the same command skips what is done and resumes what is not: training is done when the run's
metrics.json reports at least --steps steps (an interrupted one resumes from checkpoints/last.ckpt), an evaluation
when its metrics.json is newer than predictor.pt (and, closed loop, has --trials trials). Settings shared between
studies are trained once (plan.py) and linked. A failed step is reported and the rest goes on; the exit status
is 1 if anything failed. W&B runs (offline) are grouped by study, job_type train or eval, tagged with every study
that uses them; `wandb sync <run>/wandb/offline-run-*` uploads them.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from .. import ROOT
from ..provenance import git_commit, write_json
from .plan import ASMC, DDIM5, PAPER, STUDIES, ZERO, Run, canonical, check_choice, plan

CELL = ("eval.payloads_g=[500]", "eval.speeds=[1.0]")  # Table II's hardest cell: 500 g at 1.0 m/s


def _metrics(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def _tags(run: Run) -> str:
    """Every study whose plan holds this run's job (W&B tags: a shared run shows on each study's dashboard)."""
    users = [s for s in STUDIES if any(r.identity == run.identity for r in plan([s], [run.seed]))]
    return "[" + ",".join(users) + "]"


def _wandb(run: Run, job_type: str, name: str, commit: str) -> list[str]:
    # ++: add or replace, so the commands keep working if the configs grow these keys
    return ["logger=default", f"logger.wandb.group={run.study}", f"logger.wandb.job_type={job_type}",
            f"run_name={name}", f"++logger.wandb.tags={_tags(run)}", f"++git_commit={commit}"]


class Steps:
    """The commands of one canonical run, each with the test that says it is already done."""

    def __init__(self, run: Run, args, commit: str):
        self.run, self.args, self.commit = run, args, commit
        self.dir = run.folder(args.root)

    def train(self) -> list[str]:
        a = self.args
        return [sys.executable, "train.py", *self.run.train_overrides(), f"trainer.max_steps={a.steps}",
                f"trainer.val_check_interval={min(500, a.steps)}", f"task_name=study_{self.run.study}",
                f"hydra.run.dir={self.dir}", *_wandb(self.run, "train", self.run.name, self.commit),
                *a.override, *a.train_override]

    def evaluate(self, kind: str, folder: str | None = None, sampler: tuple[str, ...] = ()) -> list[str]:
        """evaluate.py eval=<kind> into <run>/<folder> (default: the kind's name), the sampler overrides added."""
        a, r = self.args, self.run
        folder = folder or kind
        model = ["model=none"] if r.model == "none" else [f"ckpt_path={self.dir / 'predictor.pt'}"]
        cell = [*CELL, f"eval.trials={a.trials}"] if kind == "closed_loop" else []
        # evaluate.py logs metrics only: the W&B run's config says what was evaluated
        wb_config = (f"++logger.wandb.config={{git_commit:{self.commit},study:{r.study},setting:{r.setting},"
                     f"seed:{r.seed},model:{r.model},eval:{folder},trials:{a.trials if cell else 0}}}")
        return [sys.executable, "evaluate.py", f"eval={kind}", *model, f"seed={r.seed}", *cell, *sampler,
                f"task_name=study_{r.study}", f"hydra.run.dir={self.dir / folder}",
                *_wandb(r, "eval", f"{r.name}_{folder}", self.commit), wb_config, *a.override, *a.eval_override,
                *(a.open_loop_override if kind == "open_loop" else a.closed_loop_override)]

    def bench(self) -> list[str]:
        a = self.args
        return [sys.executable, "-m", "experiments.bench_inference", "--checkpoint", str(self.dir / "predictor.pt"), "--backends", a.bench_backends,
                "--calls", str(a.bench_calls), "--ref-calls", str(max(10, a.bench_calls // 4)), "--threads", "1"]

    def _evaluated(self, kind: str) -> bool:
        out = self.dir / kind / "metrics.json"
        if not out.is_file():
            return False
        if self.run.model != "none" and out.stat().st_mtime < (self.dir / "predictor.pt").stat().st_mtime:
            return False  # trained further since
        m = _metrics(out)
        return kind != "closed_loop" or m.get("closed_loop/trials") == self.args.trials

    def _trained(self) -> bool:
        return (self.dir / "predictor.pt").is_file() and _metrics(self.dir / "metrics.json").get(
            "train/steps", -1) >= self.args.steps

    def steps(self, timed: bool) -> list[tuple[str, list[str], callable]]:
        """(label, command, done) in order; a later step runs only when the earlier ones succeeded."""
        out = []
        if self.run.model != "none":
            out.append(("train", self.train(), self._trained))
            out.append(("open_loop", self.evaluate("open_loop"), lambda: self._evaluated("open_loop")))
        out.append(("closed_loop", self.evaluate("closed_loop"), lambda: self._evaluated("closed_loop")))
        if timed and self.run.model != "none":
            out.append(("bench", self.bench(), lambda: (self.dir / "bench" / "latency.jsonl").is_file()))
            out.append((DDIM5.folder, self.evaluate("open_loop", DDIM5.folder, DDIM5.overrides),
                        lambda: self._evaluated(DDIM5.folder)))
        return out


def _run_steps(steps: Steps, timed: bool) -> list[str]:
    """One run's steps in order, skipping the done ones; stops at the first failure, which it returns."""
    folder = steps.dir
    print(f"{folder}", flush=True)
    for label, cmd, done in steps.steps(timed):
        if done():
            print(f"  {steps.run.name} {label:11s} done, skipped", flush=True)
        elif not _execute(label, cmd, folder, steps.run.name):
            return [f"{folder} {label}"]
    return []


def _link(run: Run, target: Run, root: Path, dry: bool) -> str:
    here, there = run.folder(root), target.folder(root)
    rel = os.path.relpath(there, here.parent)
    if not dry and not here.exists():
        here.parent.mkdir(parents=True, exist_ok=True)
        here.symlink_to(rel, target_is_directory=True)
    return f"[link] {here} -> {rel}"


def _execute(label: str, cmd: list[str], folder: Path, name: str = "") -> bool:
    """Run one step with its output in <folder>/<label>.log; the bench's JSON lines become bench/latency.jsonl."""
    folder.mkdir(parents=True, exist_ok=True)
    log = folder / f"{label}.log"
    env = {**os.environ, "WANDB_MODE": os.environ.get("WANDB_MODE", "offline"), "WANDB_SILENT": "true"}
    t0 = time.perf_counter()
    with open(log, "w") as f:
        proc = subprocess.run(cmd, cwd=ROOT, env=env, stdout=f, stderr=subprocess.STDOUT, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode == 0 and label == "bench":
        lines = [ln for ln in log.read_text().splitlines() if ln.startswith("{")]
        write_json_lines(folder / "bench" / "latency.jsonl", lines)
    status = "ok" if proc.returncode == 0 else f"FAILED ({proc.returncode}), see {log}"
    print(f"  {name} {label:11s} {wall:7.1f} s  {status}", flush=True)
    if proc.returncode:
        print("    " + "\n    ".join(log.read_text().splitlines()[-8:]), flush=True)
    return proc.returncode == 0


def write_json_lines(path: Path, lines: list[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(ln + "\n" for ln in lines))
    os.replace(tmp, path)


def report(args, studies: list[str]) -> list[tuple[str, list[str]]]:
    """The pages after the runs: each study's table and figure, its dashboard PNG, and the paper's figures from the
    first seed's paper-point run, no-encoder run and controller-alone flight."""
    out, py = args.results_dir, [sys.executable, "-m"]
    cmds = []
    for s in studies:
        cmds.append((f"aggregate_{s}", [*py, "experiments.study.aggregate", str(args.root / s), "--out-dir", str(out),
                                        "--latency-path", args.bench_backends.split(",")[0],
                                        "--wandb"]))  # the page, table and figures as media of an offline run
        cmds.append((f"dashboard_{s}", [*py, "experiments.study.dashboard", str(args.root / s), "--out",
                                        str(out / f"dashboard_{s}.png")]))
    first = {r.setting: canonical(r).folder(args.root) for r in plan(studies[:1], args.seeds[:1])}
    paper_point = {f"{symbol}{value}" for symbol, value in PAPER.items()}
    paper = next(folder for setting, folder in first.items() if setting in paper_point)
    cmds.append(("figures", [*py, "experiments.study.figures", "all", "--regime", str(paper / "predictor.pt"),
                             "--plain", str(first[ZERO] / "predictor.pt"), "--closed-loop", str(paper / "closed_loop"),
                             str(first[ASMC] / "closed_loop"), "--labels", "regime diffusion", "ASMC alone",
                             "--out-dir", str(out / "figures")]))
    return cmds


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--study", required=True, help=f"one of {sorted(STUDIES)} or all")
    ap.add_argument("--steps", type=int, default=3000, help="training steps per run (the paper: 50000)")
    ap.add_argument("--seeds", type=int, nargs="+", help="default: the seeds its experiment config sweeps")
    ap.add_argument("--trials", type=int, default=10, help="closed-loop trials on the 500 g, 1.0 m/s cell")
    ap.add_argument("--root", type=Path, default=Path("outputs/study"))
    ap.add_argument("--dry-run", action="store_true", help="print the planned commands and exit")
    ap.add_argument("--override", nargs="*", default=[], help="Hydra overrides for train.py and evaluate.py")
    ap.add_argument("--train-override", nargs="*", default=[], help="Hydra overrides for train.py only")
    ap.add_argument("--eval-override", nargs="*", default=[], help="Hydra overrides for evaluate.py only")
    ap.add_argument("--open-loop-override", nargs="*", default=[], help="... for eval=open_loop only")
    ap.add_argument("--closed-loop-override", nargs="*", default=[], help="... for eval=closed_loop only")
    ap.add_argument("--bench-backends", default="eager", help="bench_inference.py --backends for the K study")
    ap.add_argument("--bench-calls", type=int, default=200)
    ap.add_argument("--jobs", type=int, default=1, help="runs at once (2 on a 2-core CPU, with --train-override "
                    "threads=1); the K study's latencies are then measured beside another job")
    ap.add_argument("--results-dir", type=Path, default=Path("experiments/results"),
                    help="where the pages go (aggregate.py, dashboard.py, figures.py)")
    ap.add_argument("--no-report", dest="report", action="store_false", help="runs only, no pages")
    args = ap.parse_args(argv)
    check_choice("--study", args.study, {*STUDIES, "all"})
    for name in ("steps", "trials", "bench_calls", "jobs"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name.replace('_', '-')}={getattr(args, name)} must be >= 1")
    chosen = list(STUDIES) if args.study == "all" else [args.study]
    args.seeds = args.seeds or sorted({seed for name in chosen for seed in STUDIES[name].seeds})
    if len(set(args.seeds)) != len(args.seeds) or min(args.seeds) < 0:
        raise SystemExit(f"--seeds {args.seeds}: give distinct seeds >= 0")
    args.root = args.root if args.root.is_absolute() else ROOT / args.root
    args.results_dir = args.results_dir if args.results_dir.is_absolute() else ROOT / args.results_dir
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    studies = list(STUDIES) if args.study == "all" else [args.study]
    commit = git_commit(ROOT)
    runs = plan(studies, args.seeds)
    jobs = {}  # canonical identity -> (canonical run, timed)
    for r in runs:
        c = canonical(r)
        timed = jobs.get(c.identity, (c, False))[1] or r.study == "steps"
        jobs[c.identity] = (c, timed)
    t_start = time.time()
    command = shlex.join(["python", "-m", "experiments.study.run", *(sys.argv[1:] if argv is None else argv)])
    if not args.dry_run:
        for s in studies:
            write_json(args.root / s / "study.json", {
                "command": command,
                "commit": commit, "steps": args.steps, "seeds": args.seeds, "trials": args.trials,
                "started_unix": t_start})
    failed = []
    if args.dry_run:
        for c, timed in jobs.values():
            print(f"{c.folder(args.root)}")
            for label, cmd, _ in Steps(c, args, commit).steps(timed):
                print(f"  [{label}] {shlex.join(cmd)}")
    else:
        with ThreadPoolExecutor(args.jobs) as pool:  # each worker waits on its run's subprocesses, one at a time
            for f in pool.map(lambda job: _run_steps(Steps(job[0], args, commit), job[1]), jobs.values()):
                failed += f
    for r in runs:
        c = canonical(r)
        if c != r:
            print(_link(r, c, args.root, args.dry_run))
    if args.report:
        for label, cmd in report(args, studies):
            if args.dry_run:
                print(f"[{label}] {shlex.join(cmd)}")
            elif not _execute(label, cmd, args.root):
                failed.append(label)
    print(f"{len(jobs)} runs ({len(runs)} planned, {len(runs) - len(jobs)} shared), "
          f"{time.time() - t_start:.0f} s" + (f", {len(failed)} failed: {failed}" if failed else ""))
    if not args.dry_run:
        for s in studies:
            meta = json.loads((args.root / s / "study.json").read_text())
            write_json(args.root / s / "study.json", {**meta, "wall_s": time.time() - t_start, "failed": failed})
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
