"""User errors: one exception type for every mistake a user can fix, and the one-line report of the entry points.

A ``UserError`` names the bad value (or file) and what is allowed. ``train.py`` and ``evaluate.py`` print it as one
line, ``error: <message>``, on stderr and exit with status 2, without a traceback. Every other exception is a bug and
keeps its traceback. ``AERMANI_DEBUG=1`` re-raises user errors too, with the full traceback.
"""

from __future__ import annotations

import contextlib
import os
import sys

DEBUG_ENV = "AERMANI_DEBUG"
EXIT_USER_ERROR = 2
# Raised by config checks (ours and the libraries'), file opens and permission checks: about the input, not a bug,
# as long as only checking code runs inside `user_input()`.
INPUT_ERRORS = (ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError)


class UserError(ValueError):
    """A mistake the user can fix: a bad config value, a missing or foreign file, a full disk.

    A ValueError, so callers that catch ValueError (and the tests that expect one) keep working."""


class MissingFileError(UserError, FileNotFoundError):
    """A file the user named does not exist (also a FileNotFoundError, for callers that catch that)."""


@contextlib.contextmanager
def user_input():
    """Inside, every INPUT_ERRORS exception is the user's and re-raised as a UserError (chained to the original).
    Wrap only code that checks input (config resolution, model construction, file checks), never the work."""
    try:
        yield
    except UserError:
        raise
    except INPUT_ERRORS as e:
        raise UserError(_message(e)) from e


def _message(e: BaseException) -> str:
    if isinstance(e, OSError) and e.filename is not None and e.strerror:
        return f"{e.filename}: {e.strerror}"
    text = str(e) or type(e).__name__
    return "; ".join(part.strip() for part in text.splitlines() if part.strip())


def debug() -> bool:
    return os.environ.get(DEBUG_ENV, "").strip() not in ("", "0", "false", "no")


def report(fn, *args, **kwargs):
    """Call fn; a UserError ends the process with one stderr line and exit status 2 (AERMANI_DEBUG=1: re-raised,
    and Hydra told to print the whole traceback)."""
    try:
        return fn(*args, **kwargs)
    except UserError as e:
        if debug():
            os.environ["HYDRA_FULL_ERROR"] = "1"
            raise
        sys.stdout.flush()
        print(f"error: {_message(e)}", file=sys.stderr, flush=True)
        sys.exit(EXIT_USER_ERROR)
