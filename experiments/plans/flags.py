"""The plans' command lines: a parser whose every refusal is one line on stderr (`error: ...`, exit status 2) naming
the bad value and what is allowed, and the checks the plans make with it before any work."""

from __future__ import annotations

import argparse


class Parser(argparse.ArgumentParser):
    def error(self, message: str):
        self.exit(2, f"error: {message}\n")


def _shown(value) -> str:
    return " ".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)


def check(parser: Parser, ok: bool, flag: str, value, allowed: str) -> None:
    """Refuse ``flag value`` unless ``ok``, saying what is ``allowed``."""
    if not ok:
        parser.error(f"{flag} {_shown(value)}: {allowed}")


def check_choices(parser: Parser, flag: str, values, allowed) -> None:
    """Each value once, each one of ``allowed``."""
    bad = [v for v in values if v not in allowed]
    check(parser, not bad, flag, bad, f"not allowed; choose from {' '.join(map(str, allowed))}")
    check(parser, len(set(values)) == len(values), flag, values, "give each value once")


def check_seeds(parser: Parser, flag: str, seeds) -> None:
    check(parser, min(seeds, default=0) >= 0 and len(set(seeds)) == len(seeds), flag, seeds,
          "give distinct seeds >= 0")
