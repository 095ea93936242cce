"""Helper of tests/test_training_fast.py (not a test): a few steps of `trainer=ddp` on two CPU processes (gloo);
every rank writes the val/rmse_norm it logged, its own share of the validation windows and a digest of the random
state its first training step draws from to <out>/rank<r>.json.

    python tests/ddp_val_sync.py <out dir> <data root>
"""

import json
import sys
from pathlib import Path

import lightning as L
import torch
from omegaconf import OmegaConf

from aermani.data.datamodule import FlightDataModule
from aermani.models.base import WindowSpec
from aermani.training.run import build_module
from aermani.vehicle import arm_vehicle

ARM = arm_vehicle()

ROOT = Path(__file__).resolve().parents[1]


class RankReport(L.Callback):
    def __init__(self, out: Path):
        self.out, self.rng = out, None

    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        if self.rng is None:  # the generator the first step's diffusion noise comes from
            self.rng = torch.get_rng_state().sum().item()

    def on_validation_end(self, trainer, module):
        err = module.val_err  # the local states (torchmetrics restores them after the synced compute)
        local = (err.sq / err.n.clamp_min(1)).sqrt().mean()
        report = {"rank": trainer.global_rank, "world": trainer.world_size,
                  "val/rmse_norm": float(trainer.callback_metrics["val/rmse_norm"]),
                  "local_n": int(err.n), "local_rmse_norm": float(local), "rng": self.rng}
        (self.out / f"rank{trainer.global_rank}.json").write_text(json.dumps(report))


def main(out: str, data_root: str) -> None:
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=[
            "model=regime_diffusion", "trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2",
            "data.flight_s=12", "data.validation.duration_s=8", "data.segment_s=4", "data.batch_size=32",
            f"data.root={data_root}", "paths.output_dir=" + out, "model.val_backend=eager", "model.val_samples=4",
            "model.config.down_dims=[16,32]", "model.config.cond_dim=32", "model.config.time_dim=16"])
    torch.set_num_threads(1)
    spec = WindowSpec.from_cfg(cfg.window, **ARM.window_dims())
    module = build_module(cfg, spec)
    dm = FlightDataModule(OmegaConf.to_container(cfg.data, resolve=True), spec)
    trainer = L.Trainer(accelerator="cpu", devices=2, strategy="ddp", max_steps=2, val_check_interval=2,
                        check_val_every_n_epoch=None, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0,
                        callbacks=[RankReport(Path(out))])
    trainer.fit(module, datamodule=dm)


if __name__ == "__main__":
    main(*sys.argv[1:3])
