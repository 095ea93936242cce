"""Where a result came from: git commit, hardware, and the header a results page starts with; figures and pages
written so that no reader sees a partial file."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from pathlib import Path

from aermani import atomic_files
from aermani.atomic_files import write_text

from . import ROOT


def git_commit(root: Path) -> str:
    """Short commit of the working tree, '+dirty' when tracked files differ from it; 'unknown' outside git."""
    def git(*a):
        return subprocess.run(["git", *a], cwd=root, capture_output=True, text=True, check=False)

    head = git("rev-parse", "--short", "HEAD")
    if head.returncode:
        return "unknown"
    dirty = git("status", "--porcelain", "--untracked-files=no").stdout.strip()
    return head.stdout.strip() + ("+dirty" if dirty else "")


def hardware() -> str:
    """CPU model and core count from /proc/cpuinfo, memory, load; the platform string where /proc is absent."""
    try:
        info = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.platform()
    models = [ln.split(":", 1)[1].strip() for ln in info if ln.startswith("model name")]
    cpu = f"{models[0]} x {len(models)}" if models else platform.processor() or platform.machine()
    try:
        kb = next(int(ln.split()[1]) for ln in Path("/proc/meminfo").read_text().splitlines()
                  if ln.startswith("MemTotal"))
        mem = f", {kb / 2**20:.0f} GiB"
    except (OSError, StopIteration):
        mem = ""
    return f"{cpu}{mem}, no GPU used, load avg {os.getloadavg()[0]:.2f} when written"


def write_json(path: Path, obj) -> Path:
    """Atomically (temporary file, then rename): no reader ever sees a partial file."""
    return write_text(path, json.dumps(obj, indent=1, sort_keys=True))


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (no display on the machines this runs on)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path, dpi: int = 110) -> Path:
    """Write a PNG atomically (temporary file, then rename) and close the figure."""
    saved = atomic_files.save_figure(fig, path, dpi=dpi, bbox_inches="tight")
    pyplot().close(fig)
    return saved


def header(title: str, command: str, commit: str, wall_s: float | None, budget: str, extra: list[str] = ()) -> str:
    """The Markdown header: what was run, at which commit, on what, for how long, at which budget."""
    wall = "n/a" if wall_s is None else f"{wall_s:.0f} s ({wall_s / 3600:.2f} h)"
    lines = [f"# {title}", "", f"- command: `{command}`", f"- commit: {commit} (written at {git_commit(ROOT)})",
             f"- hardware: {hardware()}", f"- wall time: {wall}", f"- budget: {budget}",
             f"- written: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}", *[f"- {e}" for e in extra], ""]
    return "\n".join(lines)
