"""Work off an experiment's command lines: jobs of steps, each step skipped when done, a lock per job, N jobs at once.

A plan (experiments/plans/) turns its parameters into Jobs and hands them to ``run``:

- a Step is one command line (train.py, evaluate.py, ...), run in the repository root with its output in its log;
- the skip rule (``is_done``, the only one): a step is done when the file it writes exists, is newer than the file
  (or folder: a run's predictor) it read, and reports at least the values it must (a training: at least its budget's
  steps; a closed loop: at least its trials);
- a Job is one run's steps in order; a step whose ``needs`` failed is not started, the others still are;
- each job holds a lock file (flock) while it works: a second process working off the same plan skips that job;
- ``workers`` jobs at once, each command with one torch thread (OMP_NUM_THREADS=1) and W&B offline unless set;
- a plan whose later work depends on earlier results (the budget rule) hands its jobs to a ``Scheduler`` in groups:
  a group's follow-up runs as soon as that group has finished and may submit more, so no worker waits on a barrier
  while other work is queued; queued jobs start highest priority first;
- a failure is reported (with its log's last lines) and the rest goes on; ``run`` returns the failed steps.

Rerunning a plan therefore resumes it: what is done is skipped, an interrupted training resumes from its last.ckpt
(train.py's own resume), and what was trained further since it was scored is scored again.
"""

from __future__ import annotations

import fcntl
import heapq
import itertools
import os
import shlex
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from . import ROOT, warm_start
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
    row: str = ""                # the plan's row it belongs to (a model of the zoo: the budget rule's unit)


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
    """Run one command line in ROOT, its stdout and stderr into ``log``; its exit status. This interpreter's
    scripts and modules run forked from a process that has imported torch and Lightning (warm_start.py)."""
    log.parent.mkdir(parents=True, exist_ok=True)
    if warm_start.enabled() and warm_start.runnable(command):
        return warm_start.execute(command, log, ROOT, environment())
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


class Scheduler:
    """Jobs run ``workers`` at once, highest ``priority`` first (ties in submission order). ``submit`` takes a group
    of jobs and a follow-up, called in ``wait``'s thread (one at a time, so follow-ups never race) once each job of
    the group has finished; a follow-up may submit more groups. ``wait`` returns when nothing is queued, running or
    left to follow up, with the failed steps in the order they failed."""

    def __init__(self, workers: int, locks: Path):
        self.workers, self.locks = workers, locks
        self._queue: list = []  # heap of (-priority, order, job, group)
        self._order = itertools.count()
        self._ready: list[Callable[[], None]] = []  # follow-ups of finished groups
        self._left: dict[int, int] = {}  # group -> its jobs not finished yet
        self._then: dict[int, Callable[[], None] | None] = {}
        self._busy, self._following = 0, False  # jobs running; a follow-up running
        self._failed: list[str] = []
        self._changed = threading.Condition()

    def submit(self, jobs: list[Job], then: Callable[[], None] | None = None, priority: float = 0.0) -> None:
        with self._changed:
            group = next(self._order)
            self._then[group] = then
            self._left[group] = len(jobs)
            for job in jobs:
                heapq.heappush(self._queue, (-priority, next(self._order), job, group))
            if not jobs:
                self._finish(group)
            self._changed.notify_all()

    def _finish(self, group: int) -> None:
        then = self._then.pop(group)
        del self._left[group]
        if then is not None:
            self._ready.append(then)

    def _idle(self) -> bool:
        """Nothing queued, running or left to follow up: the end (called with the lock held)."""
        return not (self._queue or self._left or self._ready or self._busy or self._following)

    def _work(self) -> None:
        while True:
            with self._changed:
                while not self._queue and not self._idle():
                    self._changed.wait()
                if not self._queue:
                    return
                _, _, job, group = heapq.heappop(self._queue)
                self._busy += 1
            failed = run_job(job, self.locks)
            with self._changed:
                self._busy -= 1
                self._failed += failed
                self._left[group] -= 1
                if not self._left[group]:
                    self._finish(group)
                self._changed.notify_all()

    def wait(self) -> list[str]:
        workers = [threading.Thread(target=self._work, daemon=True) for _ in range(self.workers)]
        for worker in workers:
            worker.start()
        while True:
            with self._changed:
                while not self._ready and not self._idle():
                    self._changed.wait()
                if not self._ready:
                    break
                then, self._following = self._ready.pop(0), True
            try:
                then()  # outside the lock: it may submit
            finally:
                with self._changed:
                    self._following = False
                    self._changed.notify_all()
        for worker in workers:
            worker.join()
        return self._failed


def show(jobs: list[Job]) -> None:
    """The dry run: each step's command line, or that it is done."""
    for job in jobs:
        for step in job.steps:
            what = "done, skipped" if step.done() else shlex.join(step.command)
            print(f"[{job.name} {step.name}] {what}")


def python(*args: str) -> tuple[str, ...]:
    """A command line of this interpreter (train.py, evaluate.py, -m <module>)."""
    return (sys.executable, *args)


def run(jobs: list[Job], workers: int, locks: Path) -> list[str]:
    """Every job, ``workers`` at once in the given order; the failed steps."""
    scheduler = Scheduler(workers, locks)
    scheduler.submit(jobs)
    return scheduler.wait()
