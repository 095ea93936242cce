"""One run per run folder: the second train.py / evaluate.py started into a folder another one is using is refused
in one line, naming the holder's pid, instead of clobbering its logs and checkpoints.

The lock is a file in the run folder holding the holder's pid, locked with flock(2) for as long as the run lives.
The kernel drops that lock when its process ends however it ends (kill -9 included), so a lock file left behind
by a dead run is stale by construction: the next run takes it over (and says so in its log).
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
from pathlib import Path

from aermani.errors import UserError

LOCK_NAME = ".run.lock"
# Under DDP every rank runs the entry point into the same folder; rank 0 holds the lock for all of them.
_RANK_VARS = ("RANK", "LOCAL_RANK", "NODE_RANK", "SLURM_PROCID")
log = logging.getLogger(__name__)


def _is_secondary_rank() -> bool:
    return any(os.environ.get(k, "0").strip() not in ("", "0") for k in _RANK_VARS)


def _read_pid(fd: int) -> str:
    os.lseek(fd, 0, os.SEEK_SET)
    return os.read(fd, 64).decode(errors="replace").strip() or "unknown"


def _acquire(folder: Path) -> int:
    path = folder / LOCK_NAME
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_pid(fd)
            os.close(fd)
            raise UserError(f"run folder {folder} is in use by another run (pid {holder}, lock {path}); wait for "
                            "it to end or choose another folder (hydra.run.dir=...)") from None
        # A holder that ended between our open and flock removed the file we locked: lock the current one.
        if os.path.exists(path) and os.stat(path).st_ino == os.fstat(fd).st_ino:
            break
        os.close(fd)
    previous = _read_pid(fd)
    if previous != "unknown":
        log.info("run folder %s: took over the stale lock of pid %s (no longer running)", folder, previous)
    os.ftruncate(fd, 0)
    os.lseek(fd, 0, os.SEEK_SET)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


class RunLock:
    """Held from ``acquire`` until ``release`` (or the process ends)."""

    def __init__(self, folder: Path, fd: int | None):
        self.folder, self._fd = folder, fd

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.folder / LOCK_NAME)
        os.close(self._fd)
        self._fd = None


def acquire(folder) -> RunLock:
    """The run folder's lock; UserError (one line) while another live process holds it. Secondary DDP ranks get
    a lock that holds nothing (rank 0's covers the folder)."""
    folder = Path(folder)
    return RunLock(folder, None if _is_secondary_rank() else _acquire(folder))
