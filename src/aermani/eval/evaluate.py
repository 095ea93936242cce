"""Compose and run one evaluation from a Hydra config (called by the root ``evaluate.py``).

The eval node names its runner (eval/runner.py): eval=open_loop scores Table I's row (eval/open_loop.py), eval=
closed_loop flies Table II's (eval/closed_loop.py); model=none evaluates the controller alone (no learned model).
The runner is built once (its settings refused before any work), the checkpoint loaded once and checked by the
runner, then handed to it; metrics.json and the loggers get what it returns.
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from aermani.conventions import to_plain
from aermani.eval.metrics import write_metrics_json
from aermani.run_loggers import build_loggers, finish_wandb, log_figures

log = logging.getLogger(__name__)


def checkpoint_path(cfg: DictConfig) -> str | None:
    """The checkpoint to evaluate; None for the controller alone (model=none)."""
    if (cfg.get("model") or {}).get("name") == "none":
        return None
    if not cfg.get("ckpt_path"):
        raise ValueError("ckpt_path is required (a training run's predictor or .ckpt), or pass model=none")
    return str(cfg.ckpt_path)


def prepare(cfg: DictConfig) -> tuple:
    """(runner, predictor): the runner the eval node names, built with the run folder, and the checkpoint loaded
    (None: the controller alone), which the runner has checked. Refuses bad input before any flight or scoring."""
    from aermani.eval.runner import build_runner
    from aermani.runtime.artifact import load_artifact

    # None where no Hydra run names the folder (a config composed in Python without paths.output_dir): the checks
    # need none, and evaluate() reads cfg.paths.output_dir itself.
    out_dir = OmegaConf.select(cfg, "paths.output_dir", default=None, throw_on_resolution_failure=False)
    runner = build_runner(cfg.eval, out_dir=out_dir)
    path = checkpoint_path(cfg)
    predictor = load_artifact(path) if path else None  # a missing, corrupt or foreign file: refused here
    runner.check(predictor)
    return runner, predictor


def closed_loop_config(cfg: DictConfig) -> dict:
    """ClosedLoopConfig's fields from a composed eval=closed_loop config (the protocol and the configs wired into
    it), for scripts that fly it themselves."""
    return to_plain(cfg.eval)


def evaluate(cfg: DictConfig, prepared: tuple | None = None) -> dict:
    """Run the evaluation; ``prepared``: what prepare(cfg) returned when the caller ran it already."""
    runner, predictor = prepared if prepared is not None else prepare(cfg)
    out_dir = Path(cfg.paths.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics = runner.run(predictor)
    write_metrics_json(out_dir / "metrics.json", metrics)
    loggers = build_loggers(cfg.get("logger"))
    for lg in loggers:
        lg.log_metrics({k: v for k, v in metrics.items() if isinstance(v, (int, float))})
    log_figures(loggers, {p.stem: p for p in [out_dir / "h_vs_hat.png", *sorted(out_dir.glob("plots/*.png"))]})
    for lg in loggers:
        lg.finalize("success")
    finish_wandb(loggers)
    log.info("%s: %s", runner.name, (out_dir / "table.md").read_text() if (out_dir / "table.md").exists() else metrics)
    return metrics
