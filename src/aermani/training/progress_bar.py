"""Training progress over a step-based run's optimizer steps: on a terminal, Lightning's rich bar with one task for
the whole run (the base class resets its task at every epoch, which restarted the elapsed time and read a resumed
or multi-epoch run's rate from the jump in steps); off a terminal (a log file, CI, nohup), a plain line every
``AERMANI_PROGRESS_S`` seconds with step, rate, ETA and the latest validation score (console.PlainProgress).
Closed-form fits (one pass, no optimizer steps) show no bar: it only ever read 1/1 at 0.00it/s."""

from __future__ import annotations

import sys

from lightning.pytorch.callbacks import RichProgressBar

from aermani.console import PlainProgress


class StepProgressBar(RichProgressBar):
    def __init__(self, score: str = "val/rmse_norm", **kwargs) -> None:
        super().__init__(**kwargs)
        self.score = score  # the validation metric the plain line reports
        self._plain: PlainProgress | None = None

    def _by_steps(self) -> bool:
        return self.trainer.max_steps is not None and self.trainer.max_steps > 0

    def _on_terminal(self) -> bool:
        forced = self._console_kwargs.get("force_terminal")
        return bool(forced) if forced is not None else sys.stdout.isatty()

    @property
    def total_train_batches(self):
        return self.trainer.max_steps if self._by_steps() else super().total_train_batches

    def _get_train_description(self, current_epoch: int) -> str:
        return f"{'Steps':{len(self.validation_description)}}" if self._by_steps() else \
            super()._get_train_description(current_epoch)

    def on_train_start(self, trainer, pl_module) -> None:
        if not self._by_steps():
            self.disable()
        elif not self._on_terminal():
            self.disable()
            if trainer.is_global_zero:  # one line per interval, not one per DDP process
                self._plain = PlainProgress(trainer.max_steps, "training", "steps", done=trainer.global_step)
        super().on_train_start(trainer, pl_module)

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        if self.is_disabled or not self._by_steps() or self.train_progress_bar_id is None:
            super().on_train_epoch_start(trainer, pl_module)
            if self.progress is not None and self.train_progress_bar_id is not None and self._by_steps():
                # the task starts at the steps done (a resume), so its rate counts only this process's steps
                self.progress.reset(self.train_progress_bar_id, total=trainer.max_steps,
                                    completed=trainer.global_step)
        # later epochs: the same task goes on, its clock and rate untouched

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx: int) -> None:
        if not self._by_steps():
            return super().on_train_batch_end(trainer, pl_module, outputs, batch, batch_idx)
        # The base's body with the step count in place of batch_idx + 1: setting both each batch fed rich's rate
        # estimate a jump of (steps - batch_idx) per step (thousands of it/s).
        if not self.is_disabled and self.train_progress_bar_id is None:  # a resume in the middle of an epoch
            self._initialize_train_progress_bar_id()
            self.progress.reset(self.train_progress_bar_id, total=trainer.max_steps, completed=trainer.global_step)
        self._update(self.train_progress_bar_id, trainer.global_step)
        self._update_metrics(trainer, pl_module)
        self.refresh()
        if self._plain is not None:
            self._plain.update(trainer.global_step, self._score(trainer))

    def on_train_end(self, trainer, pl_module) -> None:
        if self._plain is not None:
            self._plain.finish(trainer.global_step, self._score(trainer))
            self._plain = None
        super().on_train_end(trainer, pl_module)

    def _score(self, trainer) -> str:
        value = trainer.callback_metrics.get(self.score)
        return f"{self.score} {float(value):.4g}" if value is not None else ""
