"""Compose and run one training job from a Hydra config (called by the root ``train.py``).

``check_run`` refuses everything it can before any work: the config, the model it builds, the checkpoint to resume
from, the data (a cached dataset is verified, CSV logs read, the dataset folder probed for writing). It needs neither
Lightning nor the simulator, so a refusal takes about two seconds; only then do the Trainer and the loggers start.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from aermani.errors import UserError, user_input

log = logging.getLogger(__name__)

# The training options every trainable conf/model/*.yaml states beside `config` (ResidualLitModule's parameters;
# tests/test_config_schema.py keeps the two equal). No fallbacks here: the model's YAML is their one source.
MODULE_OPTIONS = ("optimizer", "scheduler", "ema_decay", "prepare_windows", "val_windows", "val_samples", "val_backend")


def _instantiate_all(node) -> list:
    """Instantiate every entry of a dict-of-configs group (loggers, callbacks); skip nulls."""
    if not node:
        return []
    return [hydra.utils.instantiate(c) for c in node.values() if c is not None and "_target_" in c]


def check_run(cfg: DictConfig):
    """Refuse a run that cannot succeed (UserError, one line at the entry point) before anything is generated,
    trained or logged. Returns (WindowSpec, checkpoint to resume from or None)."""
    from aermani.data.config import resolve, window_dims
    from aermani.data.sources import check_before_work
    from aermani.models.base import MODEL_REGISTRY, WindowSpec, build_model
    from aermani.training.resume import check_resume, resume_path

    name = (cfg.get("model") or {}).get("name")
    if name == "none" or "config" not in (cfg.get("model") or {}):
        raise UserError(f"model={name} has nothing to train (model=none is the controller alone: fly it with "
                        f"`python evaluate.py model=none eval=closed_loop`); train one of {sorted(MODEL_REGISTRY)}")
    missing = [k for k in MODULE_OPTIONS if k not in cfg.model]
    if missing:
        raise UserError(f"model={name} lacks the training option(s) {', '.join(missing)}; a trainable model's YAML "
                        f"states every one of {', '.join(MODULE_OPTIONS)} (see conf/model/mlp.yaml)")
    with user_input():
        vehicle = data_vehicle(cfg)
        spec = WindowSpec(history=int(cfg.window.history), horizon=int(cfg.window.horizon),
                          **window_dims(resolve(OmegaConf.to_container(cfg.data, resolve=True))))
        model = build_model(name, spec, **OmegaConf.to_container(cfg.model.config, resolve=True))
    ckpt = resume_path(cfg, Path(cfg.paths.output_dir))
    if ckpt:
        check_resume(ckpt, cfg, model, vehicle)
    with user_input():
        check_before_work(OmegaConf.to_container(cfg.data, resolve=True))
    return spec, ckpt


def data_vehicle(cfg: DictConfig):
    """The vehicle of the run's data (data.vehicle: the vehicle group, ${vehicle}): it fixes every width."""
    from aermani.vehicle import vehicle_from_config

    return vehicle_from_config(OmegaConf.to_container(cfg.data, resolve=True).get("vehicle"), "data.vehicle")


def build_module(cfg: DictConfig, spec):
    from aermani.training.module import ResidualLitModule

    model_cfg = cfg.model
    return ResidualLitModule(
        model_name=model_cfg.name,
        model_config=OmegaConf.to_container(model_cfg.config, resolve=True),
        spec=spec.as_dict(),
        optimizer=hydra.utils.instantiate(model_cfg.optimizer) if model_cfg.optimizer else None,
        scheduler=hydra.utils.instantiate(model_cfg.scheduler) if model_cfg.scheduler else None,
        ema_decay=model_cfg.ema_decay,
        prepare_windows=model_cfg.prepare_windows,
        val_seed=cfg.seed,
        val_windows=model_cfg.val_windows,
        val_samples=model_cfg.val_samples,
        val_backend=model_cfg.val_backend,
    )


def train(cfg: DictConfig, checked: tuple | None = None) -> float | None:
    """Train, checkpoint, and write ``metrics.json`` plus ``predictor.pt`` into the run folder. ``checked``: what
    check_run(cfg) returned when the caller ran it already."""
    spec, ckpt = checked if checked is not None else check_run(cfg)
    import lightning as L
    import torch

    from aermani.data.datamodule import FlightDataModule
    from aermani.eval.metrics import write_metrics_json
    from aermani.runtime.artifact import save_artifact
    from aermani.training.resume import earlier_wall_s, keep_earlier_curves

    out_dir = Path(cfg.paths.output_dir)
    L.seed_everything(cfg.seed, workers=True)  # before the model is built: its initial weights follow the seed
    with user_input():  # the checks above cover the model; these add the training options (optimizer, EMA)
        module = build_module(cfg, spec)
        datamodule = FlightDataModule(OmegaConf.to_container(cfg.data, resolve=True), spec,
                                      shuffle_seed=int(cfg.seed))
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))

    trainer_kwargs = {}
    if not module.model.trainable:  # closed-form fit: one pass, no optimizer steps
        trainer_kwargs = {"max_steps": -1, "max_epochs": 1, "limit_train_batches": 1, "gradient_clip_val": None}
    trainer = hydra.utils.instantiate(
        cfg.trainer, logger=_instantiate_all(cfg.get("logger")) or False,
        callbacks=_instantiate_all(cfg.get("callbacks")), default_root_dir=str(out_dir), **trainer_kwargs,
    )
    earlier_s = 0.0
    if ckpt:  # continuing: keep the curve logged so far and the time already spent
        keep_earlier_curves(trainer.loggers)
        earlier_s = earlier_wall_s(out_dir)
    for lg in trainer.loggers:
        lg.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))
    _checkpoint_loader_position(datamodule, trainer)

    start = time.perf_counter()
    # weights_only: Lightning's own load of the (already checked) checkpoint runs no code from it either.
    trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt, weights_only=True)
    wall_s = earlier_s + time.perf_counter() - start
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


def _checkpoint_loader_position(datamodule, trainer) -> None:
    """The training loader goes into every checkpoint with its position, so a resume continues the same batches.
    One process only: under DDP Lightning shards the loader's batches across ranks, which it does only for a
    DataLoader, not for this wrapper (a DDP resume restarts the interrupted epoch's order, as Lightning does)."""
    from aermani.training.loader_state import ResumableLoader

    if trainer.world_size > 1:
        return

    make = datamodule.train_dataloader
    datamodule.train_dataloader = lambda: ResumableLoader(make(), trainer)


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
