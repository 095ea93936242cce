"""What the commands print: one line per log event, known third-party noise filtered, rich progress bars with an
ETA on a terminal (a plain progress line every ``AERMANI_PROGRESS_S`` seconds, default 30, off one), and a short
summary block at the end of a command.

``setup()`` runs at the start of every command (after Hydra has configured logging); ``progress``, ``PlainProgress``
and ``summary`` are for any long loop or command that wants them.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import sys
import time
import warnings
from collections.abc import Iterator, Mapping

# Warnings that say nothing about this project's use of the library (category, message regex). Keep each with why.
HARMLESS_WARNINGS = (
    # Lightning's own pytree helper calls a torch API that torch deprecated; nothing a user can change.
    (Warning, r".*isinstance\(treespec, LeafSpec\)"),
    # The EMA copy and frozen sub-modules are in eval mode on purpose when training starts.
    (UserWarning, r"Found \d+ module\(s\) in eval mode at the start of training"),
    # A step-based run on a small dataset: fewer batches per epoch than log_every_n_steps is expected.
    (UserWarning, r"The number of training batches \(\d+\) is smaller than the logging interval"),
    # Training is step-based over endless shuffled epochs: a resumed run draws a fresh shuffle, which is all a
    # resumable loader would add.
    (UserWarning, r"You're resuming from a checkpoint that ended before the epoch ended"),
    # Our DataLoaders run in-process on purpose (num_workers: 0; docs/decisions.md, "Window gather in numpy").
    (UserWarning, r".*does not have many workers which may be a bottleneck"),
    # Closed-form fits (linear, sysid) have no optimizer on purpose: configure_optimizers returns None.
    (UserWarning, r".*configure_optimizers` returned `None`"),
)
# Log lines from third parties that are advertising, not information (regex on the message).
NOISE_LINES = (r"^💡 Tip:", r"litlogger|litmodels|Lightning Experiments platform",
               # the seed is in the run's config; no TPU or HPU is ever asked for; the run's last line says that
               # training ended; a closed-form fit's one batch is its own setting (training/run.py)
               r"^Seed set to \d+$", r"^(TPU|HPU) available:", r"^`Trainer.fit` stopped: `max_(steps|epochs)=",
               r"^`Trainer\(limit_train_batches=1\)` was configured")
_LIGHTNING_LOGGERS = ("lightning", "lightning.pytorch", "lightning.fabric", "pytorch_lightning", "lightning_fabric")


class _DropNoise(logging.Filter):
    def __init__(self) -> None:
        super().__init__()
        self._pattern = re.compile("|".join(NOISE_LINES))

    def filter(self, record: logging.LogRecord) -> bool:
        return not self._pattern.search(record.getMessage())


_FILTER = _DropNoise()


def setup() -> None:
    """Idempotent. Lightning adds a stderr handler of its own when it is imported before logging is configured, so
    each of its lines came out twice (Hydra's and its own): its handlers go and its records reach the root logger's
    (console and the run's log file) once."""
    for category, message in HARMLESS_WARNINGS:
        warnings.filterwarnings("ignore", message=message, category=category)
    root = logging.getLogger()
    with contextlib.suppress(ImportError):  # its handler is added on import: import it now, so it goes now
        import lightning  # noqa: F401
    for name in _LIGHTNING_LOGGERS:
        lg = logging.getLogger(name)
        if root.handlers:
            for h in list(lg.handlers):
                lg.removeHandler(h)
            lg.propagate = True
        for h in lg.handlers:
            _add_filter(h)
    for h in root.handlers:
        _add_filter(h)


def _add_filter(handler: logging.Handler) -> None:
    if _FILTER not in handler.filters:
        handler.addFilter(_FILTER)


def plain_interval_s() -> float:
    """Seconds between plain progress lines off a terminal (``AERMANI_PROGRESS_S``, default 30)."""
    raw = os.environ.get("AERMANI_PROGRESS_S", "30")
    try:
        value = float(raw)
    except ValueError:
        value = -1.0
    if not value >= 0:
        from aermani.errors import UserError

        raise UserError(f"AERMANI_PROGRESS_S={raw!r} is not a number of seconds >= 0")
    return value


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class PlainProgress:
    """Progress for a log file or CI, where a bar's frames are noise: ``update(done)`` logs one line once at least
    ``interval_s`` has passed since the last (``finish`` always logs), e.g.
    ``training 1200/3000 steps (40%) | 12.5 steps/s | elapsed 0:01:36 | eta 0:02:24 | val/rmse_norm 0.412``.
    The rate is this process's (work done since it started over its wall time), so it stays true across epochs,
    and a resumed run's ETA counts only the work left."""

    def __init__(self, total: float, what: str, unit: str, done: float = 0.0, interval_s: float | None = None,
                 clock=time.monotonic, emit=None):
        self.total, self.what, self.unit = float(total), what, unit
        self.interval_s = plain_interval_s() if interval_s is None else float(interval_s)
        self._clock, self._emit = clock, emit or logging.getLogger("aermani.progress").info
        self._t0 = self._last = clock()
        self._done0 = float(done)

    def line(self, done: float, extra: str = "") -> str:
        elapsed = self._clock() - self._t0
        rate = (done - self._done0) / elapsed if elapsed > 0 else 0.0
        eta = _clock((self.total - done) / rate) if rate > 0 else "?"
        share = f" ({100 * done / self.total:.0f}%)" if self.total > 0 else ""
        parts = [f"{self.what} {done:g}/{self.total:g} {self.unit}{share}", f"{rate:.3g} {self.unit}/s",
                 f"elapsed {_clock(elapsed)}", f"eta {eta}"]
        return " | ".join(parts + ([extra] if extra else []))

    def update(self, done: float, extra: str = "") -> str | None:
        if self._clock() - self._last < self.interval_s:
            return None
        return self.finish(done, extra)

    def finish(self, done: float, extra: str = "") -> str:
        self._last = self._clock()
        text = self.line(done, extra)
        self._emit(text)
        return text


@contextlib.contextmanager
def progress(total: int, description: str, unit: str = "") -> Iterator:
    """A rich bar on stderr (stdout stays for results: tables, JSON lines) with done/total, elapsed time and ETA;
    yields ``advance(n=1)``. Off a terminal (a log file, CI) a PlainProgress line every interval and at the end
    instead, so captured output holds no frames."""
    if not sys.stderr.isatty():
        plain, done = PlainProgress(total, description, unit), [0.0]

        def advance(n=1):
            done[0] += n
            if done[0] < total:
                plain.update(done[0])

        yield advance
        plain.finish(done[0])
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
        TimeRemainingColumn

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn(unit),
               TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True)) as bar:
        task = bar.add_task(description, total=total)
        yield lambda n=1: bar.advance(task, n)


def summary(title: str, rows: Mapping[str, object]) -> str:
    """Print a short aligned block (what ran, where its outputs are) to stdout and return it."""
    width = max((len(k) for k in rows), default=0)
    lines = [f"== {title} " + "=" * max(3, 60 - len(title))]
    lines += [f"  {k:<{width}}  {v}" for k, v in rows.items()]
    text = "\n".join(lines)
    print(text, flush=True)
    return text
