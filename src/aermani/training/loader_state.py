"""The training data loader's position in every checkpoint, so a resumed run sees the batches it would have seen.

Without it a run resumed mid-epoch starts the epoch's shuffled order again from its first batch (Lightning restores
the step count, not the order), and ends measurably elsewhere. ``ResumableLoader`` wraps the DataModule's training
loader and implements Lightning's stateful-loader protocol (state_dict / load_state_dict, saved under the fit loop's
"combined_loader"): it records the shuffling generator's state at the start of the epoch, the batches trained in the
epoch, and torch's global RNG (training noise, dropout). On resume it replays the same order, skips the trained
batches and restores the global RNG once the first batch is handed out.
"""

from __future__ import annotations

import torch


def _shuffle_generator(loader):
    """The torch.Generator the loader's sampler shuffles with (DataLoader -> BatchSampler -> RandomSampler), or None."""
    sampler = getattr(loader, "sampler", None)
    return getattr(getattr(sampler, "sampler", sampler), "generator", None)


class ResumableLoader:
    def __init__(self, loader, trainer):
        self.loader, self.trainer = loader, trainer
        self._generator = _shuffle_generator(loader)
        self._epoch_start = None  # generator state when this epoch's order was drawn
        self._pending = None  # a loaded state, applied by the next __iter__

    def __len__(self) -> int:
        return len(self.loader)

    def __iter__(self):
        pending, self._pending = self._pending, None
        if pending is not None and self._generator is not None:
            self._generator.set_state(pending["generator"])
        self._epoch_start = self._generator.get_state() if self._generator is not None else None
        skip = int(pending["batches_done"]) if pending else 0
        for i, batch in enumerate(self.loader):
            if i < skip:
                continue
            if pending is not None and i == skip and pending.get("rng") is not None:
                torch.set_rng_state(pending["rng"])  # after the iterator's own draws: as where the run stopped
            yield batch

    def state_dict(self) -> dict:
        if self._epoch_start is None:
            return {}
        progress = self.trainer.fit_loop.epoch_loop.batch_progress.current
        return {"generator": self._epoch_start, "batches_done": int(progress.completed), "rng": torch.get_rng_state()}

    def load_state_dict(self, state: dict) -> None:
        if state and "generator" in state:
            self._pending = state
