"""Read a study's run folders: every metric its metrics.json files hold, and which of them the pages show.

The metric names are matched by glob (fnmatch: `*` also crosses `/`), so renamed or added scores under the same
prefix are picked up without a code change. The plotted ones, one panel each for every key that matches:

    open_loop/rmse_norm                 Table I mean over H1..H8 of the normalized RMSE of the point estimate
    open_loop/crps                      Table I CRPS (normalized units, mean over components)
    open_loop_events*/rmse_norm         the same RMSE on the windows around payload events (any event subset)
    open_loop_shift*/rmse_norm          the same RMSE on the flight flown by another controller
    closed_loop/p500_v1.0/rmse_mean     Table II cell: 500 g at 1.0 m/s, mean tracking RMSE over the trials [m]

The table also shows the keys of TABLE_ONLY (ddim5/...: the K study's DDIM-5 scoring of the same checkpoint).
Per-component keys (…/H1) never match: the globs end at the score.
A wildcard does not pick the diffusion H^1 variants (`*_step1/...`): they are named explicitly where shown.
"""

from __future__ import annotations

import math
from fnmatch import fnmatchcase
from pathlib import Path

from ..runs import read_metrics
from .grid import ASMC, DDIM5, STUDIES, ZERO, parse_folder

PLOTTED = ("open_loop/rmse_norm", "open_loop/crps", "open_loop_events*/rmse_norm", "open_loop_shift*/rmse_norm",
           "closed_loop/p500_v1.0/rmse_mean")
TABLE_ONLY = ("open_loop/coverage90", "open_loop_step1/rmse_norm", "open_loop_events*/crps",
              "closed_loop/p500_v1.0/failures", f"{DDIM5.prefix}open_loop/rmse_norm", "val/rmse_norm",
              "train/wall_s")
NOT_BY_WILDCARD = "*_step[0-9]*"
EVALS = ("open_loop", "closed_loop")  # sub-folders of a run that hold an evaluation's metrics.json
RESAMPLED = (DDIM5,)  # sub-folders scoring the same checkpoint with another sampler, keys under their prefix


def load_run(folder: Path) -> dict:
    """The training metrics.json merged with those of the run's evaluations (their keys do not overlap; a
    resampled evaluation's keys carry its RESAMPLED prefix)."""
    out = {}
    sources = [(folder, ""), *((folder / e, "") for e in EVALS), *((folder / r.folder, r.prefix) for r in RESAMPLED)]
    for path, prefix in sources:
        out.update({prefix + k: v for k, v in read_metrics(path).items()})
    return {k: float(v) for k, v in out.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}


def collect(study_dir: Path) -> dict[str, dict[int, dict]]:
    """{setting: {seed: metrics}} for every <setting>_s<seed> folder (links followed) that holds any metrics."""
    out: dict[str, dict[int, dict]] = {}
    for folder in sorted(Path(study_dir).iterdir()):
        parsed = parse_folder(folder.name) if folder.is_dir() else None
        if parsed is None:
            continue
        metrics = load_run(folder)
        if metrics:
            out.setdefault(parsed[0], {})[parsed[2]] = metrics
    return out


def order(settings, study: str) -> list[str]:
    """The study's values in order, then the zero point and the controller alone; unknown names last."""
    s = STUDIES[study]
    known = [f"{s.symbol}{v}" for v in s.values] + [ZERO, ASMC]
    return [k for k in known if k in settings] + sorted(set(settings) - set(known))


def _matches(key: str, glob: str) -> bool:
    return fnmatchcase(key, glob) and ("*" not in glob or not fnmatchcase(key, NOT_BY_WILDCARD))


def matching(keys, globs) -> list[str]:
    """The keys any glob matches, in the globs' order."""
    return sorted({k for k in keys for g in globs if _matches(k, g)}, key=lambda k: (_glob_index(k, globs), k))


def _glob_index(key: str, globs) -> int:
    return next(i for i, g in enumerate(globs) if _matches(key, g))


def mean_std(values) -> tuple[float, float, int]:
    """Mean and sample standard deviation (ddof = 1; 0 for a single seed) of the finite values, and their count."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    if not v:
        return math.nan, math.nan, 0
    m = sum(v) / len(v)
    sd = math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else 0.0
    return m, sd, len(v)


def stats(runs: dict[str, dict[int, dict]], keys) -> dict[str, dict[str, tuple[float, float, int]]]:
    """{setting: {key: (mean, std, n seeds)}} over the seeds that have the key."""
    return {s: {k: mean_std([m.get(k) for m in seeds.values()]) for k in keys} for s, seeds in runs.items()}
