"""Atomic file writes: a temporary file (or folder) beside the target, renamed over it only once complete.

A crash, a kill or a full disk mid-write never leaves a partial file where a good one was; the result gets the
permissions of any other file the process creates (0644 under the usual umask 022, where mkstemp alone gives 0600).
Every file the project writes goes through ``atomic_write`` (or ``write_text``, ``save_figure``); Lightning's
checkpoints through training.checkpoint_io, which calls it too; a folder written as one (a dataset, a predictor
artifact) through ``atomic_directory``.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
import uuid
from pathlib import Path

from aermani.errors import UserError

_FULL = (errno.ENOSPC, errno.EDQUOT)
# torch.save's zip writer reports a short write (a full disk) as a RuntimeError with no errno, e.g.
# "[enforce fail at inline_container.cc:672] . unexpected pos 576 vs 534".
_TORCH_SHORT_WRITE = ("unexpected pos", "PytorchStreamWriter failed writing")


def default_file_mode() -> int:
    """0666 less the process umask: the mode open() gives a new file."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _disk_full(e: BaseException) -> bool:
    if isinstance(e, OSError):
        return e.errno in _FULL
    return isinstance(e, RuntimeError) and any(s in str(e) for s in _TORCH_SHORT_WRITE)


@contextlib.contextmanager
def naming_full_disk(path, kept: str = "the previous file is unchanged"):
    """Inside, a full disk (or quota) becomes a UserError that names the file being written."""
    try:
        yield
    except (OSError, RuntimeError) as e:
        if _disk_full(e):
            why = os.strerror(e.errno) if isinstance(e, OSError) else "a short write"
            raise UserError(f"{path}: disk full ({why}) while writing it; {kept}; free some space and rerun") from e
        raise


@contextlib.contextmanager
def atomic_write(path):
    """Yield a temporary path in the target's folder; on a clean exit it is fsynced, given the default mode and
    renamed onto ``path``. On any error it is removed and ``path`` is left as it was."""
    path = Path(path)
    with naming_full_disk(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    kept = "the previous file is unchanged" if path.exists() else "nothing was written under that name"
    try:
        with naming_full_disk(path, kept):
            yield Path(tmp)
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        os.chmod(tmp, default_file_mode())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def fsync_dir(path) -> None:
    """Make a folder's entries (a rename into it, the files in it) durable."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover (platforms without directory fds)
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_directory(path, tmp_prefix: str | None = None):
    """Yield a new empty folder beside ``path`` (``tmp_prefix`` + pid + a random part; default ``.<name>.tmp-``);
    on a clean exit its files are fsynced and given the default mode, and it takes the place of ``path``. A folder
    (or file) already at ``path`` is renamed aside first and removed after the swap: at every instant ``path`` is the
    complete old folder, the complete new one or, between the two renames, absent with the old one beside it. On any
    error the temporary folder is removed and ``path`` is left as it was; a full disk is one line naming ``path``."""
    path = Path(path)
    prefix = f".{path.name}.tmp-" if tmp_prefix is None else tmp_prefix
    tmp = path.parent / f"{prefix}{os.getpid()}-{uuid.uuid4().hex[:8]}"
    with naming_full_disk(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.mkdir()
    kept = "the previous folder is unchanged" if path.exists() else "nothing was written under that name"
    try:
        with naming_full_disk(path, kept):
            yield tmp
        mode = default_file_mode()  # a library may write 0600 (safetensors does)
        for f in tmp.iterdir():
            if f.is_file():
                with open(f, "rb") as fh:
                    os.fsync(fh.fileno())
                os.chmod(f, mode)
        fsync_dir(tmp)
        if path.exists() or path.is_symlink():
            old = path.parent / f".old-{path.name}-{uuid.uuid4().hex[:8]}"
            os.rename(path, old)
            os.rename(tmp, path)
            if old.is_dir() and not old.is_symlink():
                shutil.rmtree(old, ignore_errors=True)
            else:
                old.unlink()
        else:
            os.rename(tmp, path)
        fsync_dir(path.parent)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def write_text(path, text: str) -> Path:
    """Path.write_text, atomically."""
    path = Path(path)
    with atomic_write(path) as tmp:
        tmp.write_text(text)
    return path


def save_figure(fig, path, **savefig_kwargs) -> Path:
    """A matplotlib figure saved atomically (format from the target's suffix: the temporary name has none)."""
    path = Path(path)
    with atomic_write(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", **savefig_kwargs)
    return path
