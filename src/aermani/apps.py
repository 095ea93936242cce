"""The commands ``aermani-train`` and ``aermani-eval`` (the checkout's train.py and evaluate.py run the same).

The configs are the checkout's top-level conf/, copied into a built wheel (aermani.config_files), so an installed
wheel trains and evaluates from any folder; ``--config-dir DIR`` adds a user's own config options (new names: one named
like a shipped file is refused), ``--cfg job`` prints the composed config without running.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from aermani.config_files import CONF_DIR, check_user_config_dir
from aermani.conventions import RUN_ARTIFACT

os.environ.setdefault("WANDB_MODE", "offline")  # no account or network needed; `wandb sync` uploads later
os.environ.setdefault("WANDB_SILENT", "true")  # its ~30 lines a run become one (aermani.run_loggers.finish_wandb)


def refuse_single_run_of_sweep() -> None:
    """An experiment that declares a sweep (experiment=ablation_*, hparams_search=...) ran its defaults once when
    started without -m; stop with one line instead."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    hc = HydraConfig.get()
    params = (hc.sweeper.get("params") or {}) if "sweeper" in hc else {}
    if hc.mode == RunMode.RUN and params:
        swept = ", ".join(f"{k}: {v}" for k, v in params.items())
        print(f"error: this config sweeps {swept}; run it as a multirun with -m", file=sys.stderr)
        sys.exit(2)


def refuse_shadowed_user_configs() -> None:
    """Every folder the user added to the search path (--config-dir) is checked: one line, exit 2, on a file that
    the shipped configs would shadow."""
    from hydra.core.hydra_config import HydraConfig

    for source in HydraConfig.get().runtime.config_sources:
        if source.schema != "file":
            continue
        try:
            check_user_config_dir(source.path)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            sys.exit(2)


def _outputs(out_dir: Path, metric: str | None) -> dict:
    rows = {"run folder": out_dir}
    for name in ("metrics.json", RUN_ARTIFACT, "table.md", "checkpoints/last.ckpt", "h_vs_hat.png",
                 "learning_curves.png"):
        if (out_dir / name).exists():
            rows[name] = out_dir / name
    if metric and (out_dir / "metrics.json").is_file():
        metrics = json.loads((out_dir / "metrics.json").read_text())
        value = metrics.get(metric)
        if value is not None:
            rows[metric] = f"{value:.4f}" if isinstance(value, float) else value
            if "train/wall_s" in metrics:
                fit = f"{metrics['train/steps']} steps" if metrics.get("train/steps") else "closed-form fit"
                rows[metric] += f" ({fit}, {metrics['train/wall_s']:.1f} s)"
    return rows


_job_started = False  # set once Hydra has composed the config and made the run folder


def _run_reporting_hydra_errors(job, config_name: str):
    """Run a @hydra.main job; an error Hydra raises before the job starts (an unknown option or key, a bad
    override, an unwritable run folder) ends the process with one line and exit status 2, as a UserError does."""
    from aermani.config_errors import one_line
    from aermani.errors import EXIT_USER_ERROR, debug

    os.environ["HYDRA_FULL_ERROR"] = "1"  # Hydra raises instead of printing its own multi-line report
    try:
        return job()
    except Exception as e:
        line = None if _job_started or debug() else one_line(e, config_name)
        if line is None:
            raise
        print(f"error: {line}", file=sys.stderr, flush=True)
        sys.exit(EXIT_USER_ERROR)


def _held_run_folder(cfg: DictConfig):
    """The job's run folder, locked against a second run into it (one line, before any work)."""
    from aermani import run_lock
    from aermani.errors import report

    global _job_started
    _job_started = True
    return report(run_lock.acquire, cfg.paths.output_dir)


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="train")
def _train_job(cfg: DictConfig):
    from aermani import console
    from aermani.accel.switch import apply_accel
    from aermani.errors import report
    from aermani.training.run import check_run, train

    lock = _held_run_folder(cfg)
    try:
        refuse_shadowed_user_configs()
        refuse_single_run_of_sweep()
        apply_accel(cfg)  # accel=off: the reference paths, written over the settings they override
        # The checks first: they need no Lightning, which console.setup imports (seconds); a UserError is one line.
        checked = report(check_run, cfg)
        console.setup()
        result = report(train, cfg, checked)
        from lightning.pytorch.utilities import rank_zero_only

        if rank_zero_only.rank == 0:  # under DDP every rank runs this function; one summary
            console.summary(f"train {cfg.model.name}",
                            _outputs(Path(cfg.paths.output_dir), cfg.get("optimized_metric")))
        return result
    finally:
        lock.release()


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="eval")
def _eval_job(cfg: DictConfig):
    from aermani import console
    from aermani.accel.switch import apply_accel
    from aermani.errors import report
    from aermani.eval.checks import check_evaluation
    from aermani.eval.evaluate import evaluate

    lock = _held_run_folder(cfg)
    try:
        refuse_shadowed_user_configs()
        refuse_single_run_of_sweep()
        apply_accel(cfg)
        prepared = report(check_evaluation, cfg)  # every refusal that needs no flight and no scoring, before Lightning
        console.setup()
        report(evaluate, cfg, prepared)
        console.summary(f"eval {cfg.eval.name}", _outputs(Path(cfg.paths.output_dir), f"{cfg.eval.name}/rmse_norm"))
    finally:
        lock.release()


def train_main():
    """aermani-train, train.py."""
    return _run_reporting_hydra_errors(_train_job, "train")


def eval_main():
    """aermani-eval, evaluate.py."""
    return _run_reporting_hydra_errors(_eval_job, "eval")
