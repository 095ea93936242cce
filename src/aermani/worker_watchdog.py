"""Worker processes that end with their parent: a pool initializer for work that must not outlive a killed run.

A parent killed outright (kill -9, the OOM killer) runs no cleanup, and multiprocessing's pool workers then finish
the flight they are on (tens of seconds of CPU) before noticing. Each worker instead polls its parent's pid from a
daemon thread and exits as soon as it changes (the orphan is re-parented). Portable: no prctl, no signals.
"""

from __future__ import annotations

import os
import threading
import time

POLL_S = 0.5


def exit_with_parent(parent_pid: int, poll_s: float = POLL_S) -> None:
    """Pool initializer: start the watcher thread of this worker (pass the parent's os.getpid())."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(1)  # no cleanup: the parent is gone and nobody reads this worker's results

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
