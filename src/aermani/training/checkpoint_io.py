"""Lightning checkpoints written the way every other file of a run is (aermani.atomic_files.atomic_write).

Lightning's own TorchCheckpointIO writes through an fsspec transaction whose temporary file lives in the system's
temporary folder; committing it onto another file system is a copy, so a disk that fills up mid-copy left a
truncated best.ckpt under its final name. Here the temporary file sits beside the target and is renamed onto it
only once complete, and a full disk is a one-line error naming the checkpoint.
"""

from __future__ import annotations

import torch
from lightning.pytorch.plugins.io import TorchCheckpointIO

from aermani.atomic_files import atomic_write


class AtomicCheckpointIO(TorchCheckpointIO):
    def save_checkpoint(self, checkpoint, path, storage_options=None) -> None:
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__}.save_checkpoint takes no storage_options, got {storage_options!r}")
        with atomic_write(path) as tmp:
            torch.save(checkpoint, tmp)
