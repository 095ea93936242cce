"""Work off an experiment's command lines: jobs of steps, each step skipped when done, a lock per job, N jobs at once.

A plan (experiments/plans/) turns its parameters into Jobs and hands them to ``run``:

- a Step is one command line (train.py, evaluate.py, ...), run in the repository root with its output in its log;
- the skip rule (``is_done``, the only one): a step is done when the file it writes exists, is newer than the file
  (or folder: a run's predictor) it read, and reports at least the values it must (a training: at least its budget's
  steps; a closed loop: at least its trials);
- a Job is one run's steps in order; a step whose ``needs`` failed is not started, the others still are;
- each job holds a lock file (flock) while it works: a second process working off the same plan skips that job;
- ``workers`` jobs at once, each command with one torch thread (OMP_NUM_THREADS=1) and W&B offline unless set;
- a failure is reported (with its log's last lines) and the rest goes on; ``run`` returns the failed steps.

Rerunning a plan therefore resumes it: what is done is skipped, an interrupted training resumes from its last.ckpt
(train.py's own resume), and what was trained further since it was scored is scored again.
"""

from __future__ import annotations

import fcntl
import os
import shlex
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from . import ROOT
from .runs import UnreadableMetrics, read_metrics

LOG_TAIL = 8  # lines of a failed step's log printed with its failure


@dataclass(frozen=True)
class Step:
    name: str                    # within its job: train, open_loop, closed_loop, ...
    command: tuple[str, ...]     # run in ROOT
    log: Path                    # its stdout and stderr
    output: Path | None = None   # the file it writes (None: it always runs)
    newer_than: Path | None = None           # the file or folder it reads: its output must be newer
    at_least: tuple[tuple[str, float], ...] = ()  # (key, value) its output's JSON must report at least
    needs: str | None = None     # the step of the same job that must have succeeded (or been done) first
    note: str = ""               # shown after its name, e.g. "to 3000 steps"

    def done(self) -> bool:
        return is_done(self.output, self.newer_than, self.at_least)


@dataclass(frozen=True)
class Job:
    name: str                    # unique in its plan: the lock's name and the prefix of its lines
    steps: tuple[Step, ...]


def is_done(output: Path | None, newer_than: Path | None = None, at_least=()) -> bool:
    """The skip rule: ``output`` exists, is newer than ``newer_than`` (a file or folder, when given; when that is
    missing, the step is not done), and its JSON reports each (key, value) of ``at_least`` with at least that value.
    An unreadable output is not done: the step runs again and rewrites it."""
    if output is None or not output.is_file():
        return False
    if newer_than is not None and (not newer_than.exists()
                                   or output.stat().st_mtime_ns <= newer_than.stat().st_mtime_ns):
        return False
    if not at_least:
        return True
    try:
        reported = read_metrics(output)
    except UnreadableMetrics:
        return False
    return all(isinstance(reported.get(key), (int, float)) and reported[key] >= value for key, value in at_least)


def environment() -> dict[str, str]:
    """What every command runs with: one torch thread each (the workers share the cores), W&B offline and quiet
    unless WANDB_MODE says otherwise."""
    return {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_SILENT": "true",
            "WANDB_MODE": os.environ.get("WANDB_MODE", "offline")}


def execute(command: tuple[str, ...], log: Path) -> int:
    """Run one command line in ROOT, its stdout and stderr into ``log``; its exit status."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "w") as f:
        return subprocess.run(command, cwd=ROOT, env=environment(), stdout=f, stderr=subprocess.STDOUT).returncode


_print_lock = threading.Lock()


def say(line: str) -> None:
    with _print_lock:
        print(line, flush=True)


def _tail(log: Path) -> str:
    try:
        lines = log.read_text(errors="replace").splitlines()[-LOG_TAIL:]
    except OSError:
        return ""
    return "".join(f"\n    {line}" for line in lines)


def run_job(job: Job, locks: Path) -> list[str]:
    """One job's steps in order under its lock; the failed steps as '<job> <step>' (none when another process
    holds the lock: that one is working on it)."""
    locks.mkdir(parents=True, exist_ok=True)
    with open(locks / job.name, "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            say(f"{job.name}: being worked on by another process, skipped")
            return []
        failed, not_run = set(), set()
        for step in job.steps:
            label = f"{step.name} {job.name}" + (f" {step.note}" if step.note else "")
            if step.needs in failed | not_run:
                not_run.add(step.name)
                say(f"{label}: not run, {step.needs} did not succeed")
            elif step.done():
                say(f"{label}: done, skipped")
            else:
                start = time.monotonic()
                status = execute(step.command, step.log)
                if status:
                    failed.add(step.name)
                    say(f"{label}: FAILED (exit status {status}), see {step.log}{_tail(step.log)}")
                else:
                    say(f"{label}: {time.monotonic() - start:.0f} s")
    return [f"{job.name} {step.name}" for step in job.steps if step.name in failed]


def run(jobs: list[Job], workers: int, locks: Path) -> list[str]:
    """Every job, ``workers`` at once in the given order; the failed steps."""
    with ThreadPoolExecutor(workers) as pool:  # each worker waits on its job's commands, one at a time
        return [f for failed in pool.map(lambda job: run_job(job, locks), jobs) for f in failed]


def show(jobs: list[Job]) -> None:
    """The dry run: each step's command line, or that it is done."""
    for job in jobs:
        for step in job.steps:
            what = "done, skipped" if step.done() else shlex.join(step.command)
            print(f"[{job.name} {step.name}] {what}")


def python(*args: str) -> tuple[str, ...]:
    """A command line of this interpreter (train.py, evaluate.py, -m <module>)."""
    return (sys.executable, *args)
