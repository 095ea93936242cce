"""One LightningModule trains every residual model of the zoo through the model contract.

The module owns what every model shares: the optimizer (passed half-built by Hydra), EMA weights,
validation metrics, and the artifact written into every checkpoint.

Validation scores `val_windows` held-out windows spread evenly over all of them (the same ones at every check).
The point estimate of a probabilistic model is the mean of `val_samples` draws, as Table I scores it; one draw's
score is logged beside it (val/rmse_norm_1sample). Diffusion models draw through accel's Sampler (`val_backend`:
auto the fastest here, eager the model's own loop), which reproduces the reference reverse process for the same
generator. The squared-error sums
are torchmetrics states reduced by sum, so under DDP every rank logs the score over all ranks' windows.
"""

from __future__ import annotations

import copy

import lightning as L
import torch
from torchmetrics import Metric

from aermani.models.base import WindowSpec, build_model
from aermani.runtime.artifact import CHECKPOINT_KEY, artifact_dict
from aermani.training.ema import WeightAverage
from aermani.vehicle import h_names


class SquaredErrorSum(Metric):
    """Per-component sum of squared errors and the window count, summed over batches and DDP ranks."""

    full_state_update = False

    def __init__(self, dim: int):
        super().__init__()
        self.add_state("sq", default=torch.zeros(dim, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("n", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, err: torch.Tensor) -> None:
        err = err.double()
        self.sq += (err**2).sum(0)
        self.n += err.shape[0]

    def compute(self) -> torch.Tensor:
        """Per-component RMSE."""
        return (self.sq / self.n.clamp_min(1)).sqrt()


class ResidualLitModule(L.LightningModule):
    """Built by Hydra from the model node (conf/model/_module.yaml is the only home of the options' defaults):
    ``name`` and ``config`` choose and configure the model, ``optimizer`` and ``scheduler`` are partial (called
    with the parameters, the optimizer), the training run adds ``spec`` and ``val_seed``.

    ema_decay: the weights evaluated and deployed are their exponential moving average (models with use_ema).
    prepare_windows: how many training windows prepare() sees (closed-form fits, GP inducing points).
    val_windows / val_samples / val_backend: see the module docstring."""

    def __init__(self, name: str, config: dict, spec: dict, *, optimizer, scheduler, ema_decay: float,
                 prepare_windows: int, val_seed: int, val_windows: int | None, val_samples: int, val_backend: str):
        super().__init__()
        self.save_hyperparameters(ignore=["optimizer", "scheduler"])
        self.spec = WindowSpec(**spec)
        self.model = build_model(name, self.spec, **dict(config))
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        if not 0.0 <= ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {ema_decay}")
        if val_windows is not None and int(val_windows) < 1:
            raise ValueError(f"val_windows must be >= 1 or null (all held-out windows), got {val_windows}")
        if int(val_samples) < 1:
            raise ValueError(f"val_samples must be >= 1, got {val_samples}")
        self._average = WeightAverage(self.model, ema_decay) if self.model.use_ema else None
        self.ema = self._average.model if self._average is not None else None  # a submodule: in every checkpoint
        self.normalizer = None  # set in setup() from the datamodule (training statistics)
        self.register_buffer("prepared", torch.zeros((), dtype=torch.bool))
        self.automatic_optimization = self.model.trainable
        self.val_err = SquaredErrorSum(self.spec.h_dim)
        self.val_err_1 = SquaredErrorSum(self.spec.h_dim)
        self._sampler = None  # accel's Sampler over this validation's EMA weights
        self._val_losses = []

    # -- wiring ------------------------------------------------------------------------------
    def setup(self, stage: str) -> None:
        dm = self.trainer.datamodule
        if self.normalizer is None:
            self.normalizer = copy.deepcopy(dm.normalizer)
        self.data_schema = dm.schema
        self.vehicle = dm.vehicle
        self.data_key = dm.data_key
        dm.val_windows = self.hparams.val_windows

    def on_fit_start(self) -> None:
        # Closed-form fits and GP inducing points need data once; a resumed run is already prepared.
        if not bool(self.prepared):
            dm = self.trainer.datamodule
            self.model.set_frame_stats(self.normalizer.frame_mean, self.normalizer.frame_std)
            if hasattr(self.model, "prepare_blocks"):  # a fit streamed block by block (LinearConfig.fit_block)
                self.model.prepare_blocks(lambda: dm.prepare_blocks(self.hparams.prepare_windows,
                                                                    self.model.config["fit_block"]),
                                          dm.num_train_windows)
            elif self.model.affine:  # the logged commands too (models/residual_form.py)
                frames, H, tau = dm.prepare_subset(self.hparams.prepare_windows, with_tau=True)
                self.model.prepare(frames.to(self.device), H.to(self.device), dm.num_train_windows,
                                   tau=tau.to(self.device))
            else:
                frames, H = dm.prepare_subset(self.hparams.prepare_windows)
                self.model.prepare(frames.to(self.device), H.to(self.device), dm.num_train_windows)
            if self.ema is not None:
                self.ema.load_state_dict(self.model.state_dict())
            self.prepared.fill_(True)

    def configure_optimizers(self):
        if not self.model.trainable:
            return None
        optimizer = self.optimizer_factory(params=self.model.parameters())
        if self.scheduler_factory is None:
            return optimizer
        scheduler = self.scheduler_factory(optimizer=optimizer)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}

    @property
    def eval_model(self):
        return self.ema if self.ema is not None else self.model

    # -- training ----------------------------------------------------------------------------
    def training_step(self, batch, batch_idx):
        if not self.model.trainable:
            return None
        losses = self.model.loss(batch["frames"], batch["H"], **self._tau(batch))
        if self._loggers_write_this_step():
            for key, value in losses.items():
                self.log(f"train/{key}", value, prog_bar=key == "loss", on_step=True, on_epoch=False)
            self.log("train/lr", self.optimizers().param_groups[0]["lr"], on_step=True, on_epoch=False)
        return losses["loss"]

    def _tau(self, batch) -> dict:
        """The batch's logged commands for a control-affine model's predict/loss (models/residual_form.py)."""
        return {"tau": batch["tau"]} if self.model.affine else {}

    def _loggers_write_this_step(self) -> bool:
        """Lightning hands step metrics to the loggers only every log_every_n_steps (and on a stop); a self.log call
        is a noticeable part of a fused training step on the CPU (docs/decisions.md, "self.log only when a logger
        writes"), so the steps whose values no logger receives skip it.
        The condition is the logger connector's, at the same step count (tests/test_cli.py keeps the CSV equal)."""
        t = self.trainer
        every = t.log_every_n_steps
        return bool(t.fast_dev_run) or t.should_stop or (every > 0 and (self.global_step + 1) % every == 0)

    def on_train_start(self) -> None:
        # Every DDP rank ran seed_everything(seed) and would draw the same diffusion noise and timesteps for its
        # share of the batch; each rank after the first continues from a seed of its own (initial weights are
        # rank 0's, broadcast by DDP).
        if self.global_rank > 0:
            torch.manual_seed(torch.initial_seed() + 1_000_003 * self.global_rank)
        if self._average is not None:
            self._average.bind(self.model)  # the weights are on their device now

    def on_train_batch_end(self, outputs, batch, batch_idx) -> None:
        if self._average is not None:
            self._average.update(self.global_step)

    # -- validation --------------------------------------------------------------------------
    def on_validation_epoch_start(self) -> None:
        self.val_err.reset()
        self.val_err_1.reset()
        self._sampler = None
        self._val_losses = []

    def validation_step(self, batch, batch_idx):
        frames, H = batch["frames"], batch["H"]
        # Fixed noise per batch: validation numbers of stochastic models are reproducible.
        generator = torch.Generator(device=frames.device).manual_seed(self.hparams.val_seed + batch_idx)
        model = self.eval_model
        tau = self._tau(batch)
        draws = model.predict(frames, generator, **tau).unsqueeze(0) if tau else self.draws(frames, generator)
        self.val_err.update(draws.mean(0)[:, 0] - H[:, 0])  # draws: (n, B, S, h_dim)
        self.val_err_1.update(draws[0, :, 0] - H[:, 0])
        if self.model.trainable:
            self._val_losses.append(model.loss(frames, H, **tau)["loss"].detach())

    def draws(self, frames: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """The validation draws (n, B, S, h_dim) of the eval model: val_samples of a probabilistic model, the
        same numbers as model.sample(frames, n, generator); a deterministic model's prediction once."""
        model = self.eval_model
        if not model.probabilistic:
            return model.predict(frames, generator).unsqueeze(0)
        n = int(self.hparams.val_samples)
        if not getattr(model, "is_diffusion", False):
            return model.sample(frames, n, generator)
        if self._sampler is None:
            from aermani.accel.sampler import Sampler

            # the backends run on the CPU; elsewhere the model's own loop (backend eager)
            self._sampler = Sampler(model, self.hparams.val_backend if frames.device.type == "cpu" else "eager")
        return self._sampler(frames, n, generator, (0,))[0]

    def on_validation_epoch_end(self) -> None:
        rmse_norm = self.val_err.compute()  # synced: the sums over every rank's windows (every rank calls it)
        if int(self.val_err.n) == 0:
            return
        rmse_1 = self.val_err_1.compute()
        rmse = rmse_norm * self.normalizer.h_std.to(rmse_norm)
        metrics = {"val/rmse_norm_1sample": rmse_1.mean()}
        for i, name in enumerate(h_names(self.spec.h_dim)):
            metrics[f"val/rmse_norm/{name}"] = rmse_norm[i]
            metrics[f"val/rmse/{name}"] = rmse[i]
        if self._val_losses:
            metrics["val/loss"] = torch.stack(self._val_losses).mean()
        self.log("val/rmse_norm", rmse_norm.mean().float(), prog_bar=True, sync_dist=True)  # equal on all ranks
        self.log_dict({k: v.float() for k, v in metrics.items()}, prog_bar=False, sync_dist=True)
        self._sampler = None

    # -- checkpoint --------------------------------------------------------------------------
    def artifact(self) -> dict:
        meta = {"schema": self.data_schema, "vehicle": self.vehicle.as_dict(), "data_key": self.data_key,
                "trained_steps": int(self.global_step), "prepared": bool(self.prepared)}
        return artifact_dict(self.eval_model, self.normalizer, self.spec, meta)

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint[CHECKPOINT_KEY] = self.artifact()

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        # train.py compared the data before any work when the dataset existed; a simulated one generated only now
        # is compared here, before the first step on it.
        from aermani.training.resume import check_same_data

        check_same_data(checkpoint.get(CHECKPOINT_KEY, {}).get("meta", {}), self.data_key, "its checkpoint",
                        "start fresh in another folder (hydra.run.dir=...) or with resume=false")
