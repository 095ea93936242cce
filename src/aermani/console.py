"""What the commands print: one line per log event, known third-party noise filtered, rich progress bars with an
ETA, and a short summary block at the end of a command.

``setup()`` runs at the start of every command (after Hydra has configured logging); ``progress`` and ``summary``
are for any long loop or command that wants them.
"""

from __future__ import annotations

import contextlib
import logging
import re
import sys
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
    # Our DataLoaders run in-process on purpose (num_workers: 0 measured fastest for the window gather).
    (UserWarning, r".*does not have many workers which may be a bottleneck"),
)
# Log lines from third parties that are advertising, not information (regex on the message).
NOISE_LINES = (r"^💡 Tip:", r"litlogger|litmodels|Lightning Experiments platform")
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


@contextlib.contextmanager
def progress(total: int, description: str, unit: str = "") -> Iterator:
    """A rich bar on stderr (stdout stays for results: tables, JSON lines) with done/total, elapsed time and ETA;
    yields ``advance(n=1)``. Off a terminal (a log file, CI) it stays silent, so captured output holds no frames."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
        TimeRemainingColumn

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn(unit),
               TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True), disable=not sys.stderr.isatty()) as bar:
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
