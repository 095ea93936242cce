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
from omegaconf import DictConfig

from aermani.conventions import to_plain
from aermani.errors import UserError, user_input

log = logging.getLogger(__name__)


def _instantiate_all(node) -> list:
    """Instantiate every entry of a dict-of-configs group (loggers, callbacks); skip nulls. A setting the class
    refuses is a UserError with its own message, not Hydra's wrapper."""
    from hydra.errors import InstantiationException

    if not node:
        return []
    out = []
    for c in node.values():
        if c is None or "_target_" not in c:
            continue
        try:
            out.append(hydra.utils.instantiate(c))
        except InstantiationException as e:
            if isinstance(e.__cause__, ValueError):
                raise UserError(str(e.__cause__)) from None
            raise
    return out


def check_run(cfg: DictConfig):
    """Refuse a run that cannot succeed (UserError, one line at the entry point) before anything is generated,
    trained or logged. Returns (WindowSpec, checkpoint to resume from or None)."""
    from aermani.data.config import resolve, window_dims
    from aermani.data.sources import check_before_work
    from aermani.data.store import content_key
    from aermani.data.windows import split_windows
    from aermani.models.base import MODEL_REGISTRY, WindowSpec, build_model
    from aermani.training.resume import check_resume, resume_path

    name = (cfg.get("model") or {}).get("name")
    if name == "none" or "config" not in (cfg.get("model") or {}):
        raise UserError(f"model={name} has nothing to train (model=none is the controller alone: fly it with "
                        f"`python evaluate.py model=none eval=closed_loop`); train one of {sorted(MODEL_REGISTRY)}")
    if "_target_" not in cfg.model:
        raise UserError(f"model={name} has no training options; a trainable model's YAML extends them "
                        f"(defaults: [_module, config: <model>, _self_], as conf/model/mlp.yaml does)")
    with user_input():
        vehicle = data_vehicle(cfg)
        spec = WindowSpec.from_cfg(cfg.window, **window_dims(resolve(to_plain(cfg.data))))
        model = build_model(name, spec, **to_plain(cfg.model.config))
    check_optimizer(cfg.model, model)
    data = to_plain(cfg.data)
    with user_input():
        dataset = check_before_work(data)
        if dataset is not None:  # the windows the DataModule will cut (a simulated set is long enough by design)
            c = resolve(data)
            split_windows(dataset.train["segment"], spec.history, spec.horizon, c["val_fraction"],
                          c["seed"] if c["split_seed"] is None else c["split_seed"],
                          dataset.meta.get("heldout_segments"))
    ckpt = resume_path(cfg, Path(cfg.paths.output_dir))
    if ckpt:
        check_resume(ckpt, cfg, model, vehicle, content_key(dataset) if dataset is not None else None)
    return spec, ckpt


def data_vehicle(cfg: DictConfig):
    """The vehicle of the run's data (data.vehicle: the vehicle group, ${vehicle}): it fixes every width."""
    from aermani.vehicle import vehicle_from_config

    return vehicle_from_config(to_plain(cfg.data).get("vehicle"), "data.vehicle")


def check_optimizer(model_cfg: DictConfig, model) -> None:
    """Build the optimizer (and scheduler) once on the model's parameters: a bad setting (a negative learning
    rate, an unknown argument) is refused here, not when Lightning configures them after the loggers started."""
    if not (model_cfg.optimizer and model.trainable):
        return
    from hydra.errors import InstantiationException

    lr = model_cfg.optimizer.get("lr")
    if isinstance(lr, (int, float)) and not lr >= 0:
        raise UserError(f"model.optimizer.lr={lr}; allowed: a learning rate >= 0")
    optimizer = None  # the scheduler is tried on the optimizer just built
    for key in ("optimizer", "scheduler"):
        if not model_cfg[key]:
            continue
        try:
            factory = hydra.utils.instantiate(model_cfg[key])
            if key == "optimizer":
                optimizer = factory(params=model.parameters())
            else:
                factory(optimizer=optimizer)
        except (InstantiationException, TypeError, ValueError) as e:
            why = "; ".join(ln.strip() for ln in str(e).splitlines() if ln.strip())
            raise UserError(f"model.{key} ({model_cfg[key].get('_target_')}) refuses its settings: {why}") from None


def build_module(cfg: DictConfig, spec, **overrides):
    """The LitModule the model node names (conf/model/_module.yaml), with this run's window and seed; ``overrides``
    replace node entries. A refused setting raises the module's own error (ValueError), not Hydra's wrapper."""
    from hydra.errors import InstantiationException

    try:
        return hydra.utils.instantiate(cfg.model, spec=spec.as_dict(), val_seed=int(cfg.seed), _convert_="all",
                                       **overrides)
    except InstantiationException as e:
        raise (e.__cause__ or e) from None


def train(cfg: DictConfig, checked: tuple | None = None) -> float | None:
    """Train, checkpoint, and write ``metrics.json`` plus the artifact folder ``predictor/`` (config.json +
    model.safetensors) into the run folder. ``checked``: what check_run(cfg) returned when the caller ran it
    already."""
    spec, ckpt = checked if checked is not None else check_run(cfg)
    import lightning as L
    import torch

    from aermani.data.datamodule import FlightDataModule
    from aermani.eval.metrics import write_metrics_json
    from aermani.run_loggers import build_loggers, finish_wandb, log_figures
    from aermani.conventions import LEGACY_RUN_ARTIFACT, RUN_ARTIFACT
    from aermani.runtime.artifact import save_artifact
    from aermani.training.checkpoint_io import AtomicCheckpointIO
    from aermani.training.resume import earlier_wall_s, keep_earlier_curves

    out_dir = Path(cfg.paths.output_dir)
    L.seed_everything(cfg.seed, workers=True)  # before the model is built: its initial weights follow the seed
    with user_input():  # the checks above cover the model; these add the training options (optimizer, EMA)
        module = build_module(cfg, spec)
        datamodule = FlightDataModule(to_plain(cfg.data), spec,
                                      shuffle_seed=int(cfg.seed))
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))

    trainer_kwargs = {}
    if not module.model.trainable:  # closed-form fit: one pass, no optimizer steps
        trainer_kwargs = {"max_steps": -1, "max_epochs": 1, "limit_train_batches": 1, "gradient_clip_val": None}
    trainer = hydra.utils.instantiate(
        cfg.trainer, logger=build_loggers(cfg.get("logger")) or False,
        callbacks=_instantiate_all(cfg.get("callbacks")), default_root_dir=str(out_dir),
        plugins=[AtomicCheckpointIO()], **trainer_kwargs,
    )
    earlier_s = 0.0
    if ckpt:  # continuing: keep the curve logged so far and the time already spent
        keep_earlier_curves(trainer.loggers)
        earlier_s = earlier_wall_s(out_dir)
    for lg in trainer.loggers:
        lg.log_hyperparams(to_plain(cfg))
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
        save_artifact(out_dir / RUN_ARTIFACT, module.eval_model, module.normalizer, spec,
                      module.artifact()["meta"])
        # a run folder trained further since it wrote a predictor.pt holds one artifact, the new one
        (out_dir / LEGACY_RUN_ARTIFACT).unlink(missing_ok=True)
        write_metrics_json(out_dir / "metrics.json", metrics)
        curve = _learning_curves(trainer, out_dir, cfg.model.name)
        log_figures(trainer.loggers, {"learning_curves": curve} if curve else {})
    finish_wandb(trainer.loggers)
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


def _learning_curves(trainer, out_dir: Path, model: str) -> Path | None:
    """learning_curves.png from the CSV logger's file (none without one, or for a closed-form fit)."""
    from lightning.pytorch.loggers import CSVLogger

    from aermani.eval.plots import plot_learning_curves

    for lg in trainer.loggers:
        if isinstance(lg, CSVLogger):
            lg.save()  # flush what is buffered
            parts = sorted(Path(lg.log_dir).glob("metrics*.csv"))  # a resumed run's earlier parts too
            if parts:
                return plot_learning_curves(parts, out_dir / "learning_curves.png", title=f"training {model}")
    return None
