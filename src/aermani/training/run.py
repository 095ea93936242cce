"""Compose and run one training job from a Hydra config (called by the root ``train.py``)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import hydra
import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from aermani.eval.metrics import write_metrics_json
from aermani.models.base import WindowSpec
from aermani.runtime.artifact import save_artifact
from aermani.training.module import ResidualLitModule

log = logging.getLogger(__name__)


def _instantiate_all(node) -> list:
    """Instantiate every entry of a dict-of-configs group (loggers, callbacks); skip nulls."""
    if not node:
        return []
    return [hydra.utils.instantiate(c) for c in node.values() if c is not None and "_target_" in c]


def _resume_path(cfg: DictConfig, out_dir: Path) -> str | None:
    if cfg.get("ckpt_path"):
        path = Path(cfg.ckpt_path)
        if not path.is_file():
            raise FileNotFoundError(f"ckpt_path={cfg.ckpt_path} does not exist")
        return str(path)
    last = out_dir / "checkpoints" / "last.ckpt"
    if cfg.get("resume", True) and last.is_file():
        log.info("resuming from %s", last)
        return str(last)
    return None


def build_module(cfg: DictConfig, spec: WindowSpec) -> ResidualLitModule:
    model_cfg = cfg.model
    return ResidualLitModule(
        model_name=model_cfg.name,
        model_config=OmegaConf.to_container(model_cfg.config, resolve=True),
        spec=spec.as_dict(),
        optimizer=hydra.utils.instantiate(model_cfg.optimizer) if model_cfg.get("optimizer") else None,
        scheduler=hydra.utils.instantiate(model_cfg.scheduler) if model_cfg.get("scheduler") else None,
        ema_decay=model_cfg.get("ema_decay", 0.999),
        prepare_windows=model_cfg.get("prepare_windows", 20000),
        val_seed=cfg.seed,
    )


def train(cfg: DictConfig) -> float | None:
    """Train, checkpoint, and write ``metrics.json`` plus ``predictor.pt`` into the run folder."""
    from aermani.data.datamodule import FlightDataModule

    out_dir = Path(cfg.paths.output_dir)
    # Everything that can be wrong with the config fails here, before any data is generated.
    spec = WindowSpec(history=cfg.window.history, horizon=cfg.window.horizon)
    module = build_module(cfg, spec)
    datamodule = FlightDataModule(OmegaConf.to_container(cfg.data, resolve=True), spec)
    L.seed_everything(cfg.seed, workers=True)
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))

    trainer_kwargs = {}
    if not module.model.trainable:  # closed-form fit: one pass, no optimizer steps
        trainer_kwargs = {"max_steps": -1, "max_epochs": 1, "limit_train_batches": 1, "gradient_clip_val": None}
    trainer: L.Trainer = hydra.utils.instantiate(
        cfg.trainer, logger=_instantiate_all(cfg.get("logger")) or False,
        callbacks=_instantiate_all(cfg.get("callbacks")), default_root_dir=str(out_dir), **trainer_kwargs,
    )
    for lg in trainer.loggers:
        lg.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))

    start = time.perf_counter()
    trainer.fit(module, datamodule=datamodule, ckpt_path=_resume_path(cfg, out_dir))
    wall_s = time.perf_counter() - start
    if trainer.interrupted:
        log.warning("training interrupted; rerun the same command to resume from last.ckpt")
        return None

    trainer.validate(module, datamodule=datamodule, verbose=False)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")}
    metrics.update({
        "train/steps": int(trainer.global_step),
        "train/wall_s": wall_s,
        "model/params": _count_params(module.model),
    })
    if trainer.is_global_zero:
        save_artifact(out_dir / "predictor.pt", module.eval_model, module.normalizer, spec,
                      module.artifact()["meta"])
        write_metrics_json(out_dir / "metrics.json", metrics)
        log.info("metrics: %s", {k: round(v, 4) for k, v in metrics.items()})
    _finish_wandb(trainer)
    return metrics.get(cfg.get("optimized_metric", "val/rmse_norm"))


def _count_params(model) -> int:
    """Trainable weights; for closed-form models (sysid) the fitted coefficients, which live in buffers."""
    tensors = model.parameters() if model.trainable else model.state_dict().values()
    return int(sum(t.numel() for t in tensors))


def _finish_wandb(trainer) -> None:
    """Close the W&B run so the next job of a multirun (same process) starts its own."""
    from lightning.pytorch.loggers import WandbLogger

    if any(isinstance(lg, WandbLogger) for lg in trainer.loggers):
        import wandb

        wandb.finish()
