"""A progress bar with ETA over the closed-loop flights (off a terminal, a plain progress line at an interval), and
one line per cell as its last trial lands (stderr)."""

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
        self._progress = self._task = self._plain = None
        self._done = 0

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
            if not sys.stderr.isatty():
                from aermani.console import PlainProgress

                self._plain = PlainProgress(len(self.cells) * self.trials, f"closed loop, {self.method}", "flights")
        return self

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.stop()

    def done(self, result: dict) -> dict:
        """Count one finished flight; print its cell's line once all of the cell's trials are in. Returns result."""
        cell = (float(result["payload_g"]), float(result["speed"]))
        seen = self._seen.setdefault(cell, [])
        seen.append(result)
        self._done += 1
        if self._progress is not None:
            self._progress.advance(self._task)
            if len(seen) == self.trials:
                self._progress.console.print(self.cell_line(cell, seen), soft_wrap=True, markup=False,
                                            highlight=False)
        if self._plain is not None and self._done < len(self.cells) * self.trials:
            self._plain.update(self._done)
        return result

    def cell_line(self, cell, results: list) -> str:
        """e.g. ``p500_v1.0: 5 flights, position RMSE 0.061 ± 0.004 m (mean ± std of 4 flown through), 1 failed
        (ground_impact at 12.3 s), 24.9 s simulated each, 13 s wall``."""
        ok = [r["rmse"] for r in results if not r["failed"]]
        if len(ok) > 1:
            rmse = f"position RMSE {np.mean(ok):.3f} ± {np.std(ok):.3f} m (mean ± std of {len(ok)} flown through)"
        elif ok:
            rmse = f"position RMSE {ok[0]:.3f} m"
        else:
            rmse = "position RMSE n/a (none flown through)"
        failed = [r for r in results if r["failed"]]
        reasons = ", ".join(f"{r['failure']} at {r['t_fail']:.1f} s" for r in failed)
        failures = f"{len(failed)} failed ({reasons})" if failed else "none failed"
        flown = [r["flown_s"] for r in results if "flown_s" in r]  # simulated seconds, not the wall's
        flown = ("" if not flown else f"{flown[0]:.1f} s simulated each, " if max(flown) - min(flown) < 0.05
                 else f"{min(flown):.1f}-{max(flown):.1f} s simulated, ")
        return (f"{cell_name(*cell)}: {len(results)} flights, {rmse}, {failures}, {flown}"
                f"{sum(r['wall_s'] for r in results):.0f} s wall")
