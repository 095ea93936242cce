"""Lightning's rich progress bar, counting a step-based run's optimizer steps (its ETA is the whole run's) instead
of the batches of an epoch that never ends (max_epochs: -1 showed "Epoch 0/-2" and an ETA to the epoch's end)."""

from __future__ import annotations

from lightning.pytorch.callbacks import RichProgressBar


class StepProgressBar(RichProgressBar):
    def _by_steps(self) -> bool:
        return self.trainer.max_steps is not None and self.trainer.max_steps > 0

    @property
    def total_train_batches(self):
        return self.trainer.max_steps if self._by_steps() else super().total_train_batches

    def _get_train_description(self, current_epoch: int) -> str:
        return f"{'Steps':{len(self.validation_description)}}" if self._by_steps() else \
            super()._get_train_description(current_epoch)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx: int) -> None:
        super().on_train_batch_end(trainer, pl_module, outputs, batch, batch_idx)
        if self._by_steps():  # the base set completed = batch_idx + 1 of this epoch
            self._update(self.train_progress_bar_id, trainer.global_step)
