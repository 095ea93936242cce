"""A progress bar with ETA over the closed-loop flights, and one line per cell as its last trial lands (stderr)."""

from __future__ import annotations

import sys

import numpy as np

from aermani.eval.metrics import cell_name


class FlightProgress:
    """``with FlightProgress(payloads, speeds, trials, method) as bar: bar.done(result)`` for each finished flight."""

    def __init__(self, payloads_g, speeds, trials: int, method: str, enabled: bool = True):
        self.cells = [(float(p), float(v)) for p in payloads_g for v in speeds]
        self.trials, self.method, self.enabled = int(trials), method, enabled
        self._seen: dict = {c: [] for c in self.cells}
        self._progress = self._task = None

    def __enter__(self) -> "FlightProgress":
        if self.enabled:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
            from rich.progress import TimeRemainingColumn

            self._progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                      TextColumn("flights"), TimeElapsedColumn(), TextColumn("ETA"),
                                      TimeRemainingColumn(), console=Console(stderr=True), transient=False,
                                      disable=not sys.stderr.isatty())  # a log file gets the cell lines only
            self._progress.start()
            self._task = self._progress.add_task(f"closed loop, {self.method}", total=len(self.cells) * self.trials)
        return self

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.stop()

    def done(self, result: dict) -> dict:
        """Count one finished flight; print its cell's line once all of the cell's trials are in. Returns result."""
        cell = (float(result["payload_g"]), float(result["speed"]))
        seen = self._seen.setdefault(cell, [])
        seen.append(result)
        if self._progress is not None:
            self._progress.advance(self._task)
            if len(seen) == self.trials:
                self._progress.console.print(self.cell_line(cell, seen))
        return result

    def cell_line(self, cell, results: list) -> str:
        ok = [r["rmse"] for r in results if not r["failed"]]
        rmse = f"RMSE {np.mean(ok):.3f} ± {np.std(ok):.3f} m" if ok else "RMSE n/a"
        return (f"{cell_name(*cell)}: {len(results)} flights, {rmse}, {len(results) - len(ok)} failed, "
                f"{sum(r['wall_s'] for r in results):.0f} s of flight time")
