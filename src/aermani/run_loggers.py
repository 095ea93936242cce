"""The experiment loggers of a command (conf/logger): built from the config, W&B's console output replaced by one
line that says where the run is and how to upload it, and figures sent to W&B as media.

W&B's own banner, sparkline history, summary and sync hint (about 30 lines a run) are off (``WANDB_SILENT``, set
by the entry points); ``wandb_line`` is what remains of them."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path

log = logging.getLogger(__name__)


def build_loggers(node) -> list:
    """Instantiate every logger of a logger group node (nulls skipped)."""
    import hydra

    if not node:
        return []
    loggers = [hydra.utils.instantiate(c) for c in node.values() if c is not None and "_target_" in c]
    for lg in loggers:
        init = getattr(lg, "_wandb_init", None)
        # Lightning passes anonymous=None to wandb.init, which wandb answers with a deprecation warning every run
        if isinstance(init, dict) and init.get("anonymous") is None:
            init.pop("anonymous", None)
    return loggers


def _wandb_runs(loggers) -> list:
    """The W&B runs behind the loggers; none on a DDP rank other than 0 (its logger holds a stand-in)."""
    from lightning.pytorch.loggers import WandbLogger
    from lightning.pytorch.utilities import rank_zero_only

    if rank_zero_only.rank != 0:
        return []
    return [lg.experiment for lg in loggers if isinstance(lg, WandbLogger)]


def log_figures(loggers, figures: Mapping[str, Path]) -> None:
    """Each existing PNG as W&B media under its key (``figures/<name>``); other loggers have no media."""
    runs = _wandb_runs(loggers)
    present = {k: Path(p) for k, p in figures.items() if Path(p).is_file()}
    if not runs or not present:
        return
    import wandb

    for run in runs:
        run.log({f"figures/{k}": wandb.Image(str(p)) for k, p in present.items()})


def finish_wandb(loggers) -> str | None:
    """Close the W&B run (the next job of a multirun, same process, starts its own) and log one line: where the
    run is and the command that uploads it. Returns that line (None without W&B)."""
    runs = _wandb_runs(loggers)
    if not runs:
        return None
    run = runs[0]
    where = Path(run.settings.sync_dir)
    offline = run.settings.mode in ("offline", "dryrun")
    import wandb

    wandb.finish()
    line = (f"W&B run saved offline; upload it with: wandb sync {where}" if offline
            else f"W&B run: {run.url}")
    log.info(line)
    return line
