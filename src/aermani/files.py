"""Atomic file writes: a temporary file beside the target, renamed over it only once complete.

A crash, a kill or a full disk mid-write never leaves a partial file where a good one was; the result gets the
permissions of any other file the process creates (0644 under the usual umask 022, where mkstemp alone gives 0600).
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from pathlib import Path

from aermani.errors import UserError

_FULL = (errno.ENOSPC, errno.EDQUOT)


def default_file_mode() -> int:
    """0666 less the process umask: the mode open() gives a new file."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def naming_full_disk(path, kept: str = "the previous file is unchanged"):
    """Inside, a full disk (or quota) becomes a UserError that names the file being written."""
    try:
        yield
    except OSError as e:
        if e.errno in _FULL:
            raise UserError(f"{path}: disk full ({os.strerror(e.errno)}) while writing it; {kept}; "
                            "free some space and rerun") from e
        raise


@contextlib.contextmanager
def atomic_write(path):
    """Yield a temporary path in the target's folder; on a clean exit it is fsynced, given the default mode and
    renamed onto ``path``. On any error it is removed and ``path`` is left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        with naming_full_disk(path):
            yield Path(tmp)
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        os.chmod(tmp, default_file_mode())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
