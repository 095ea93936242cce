"""The layer factory, accel's seam for training: the layer set a diffusion model's loss runs through
(model.config.train_path), each the same function as the models' own modules (tests/test_training_fast.py,
tests/test_training_fused.py; the members of a layer set: models/layers.py).

    reference   the modules as they are (models.layers.ReferenceLayers)
    fast        convolutions as GEMMs, exp-form Mish (fast.py)
    fused       each conv + GroupNorm + activation one autograd Function over C++ kernels (fused.py); where those
                cannot run (no C++ compiler, off CPU) the reference layers, with one warning

Plain Python when imported (the config schemas read TRAIN_PATHS before torch is): a form is imported when asked for.
A loss that runs the reference layers by choice says so in a log line, once per process (a fused path that falls
back says so in its warning).
"""

from __future__ import annotations

import logging

TRAIN_PATHS = ("reference", "fast", "fused")
log = logging.getLogger(__name__)
_STATED: set[str] = set()  # {"reference"} once its log line is out


def training_layers(path: str, device="cpu"):
    """The layer set of train_path `path` for tensors on `device`."""
    if path not in TRAIN_PATHS:
        raise ValueError(f"train_path must be one of {TRAIN_PATHS}, got {path!r}")
    if path == "reference" and path not in _STATED:
        _STATED.add(path)
        log.info("train_path=reference: the loss runs through the models' own layers")
    return _layers(path, device)


def _layers(path: str, device):
    if path == "fast":
        from aermani.accel.layers.fast import FastLayers

        return FastLayers
    if path == "fused":
        from aermani.accel.layers import fused

        if fused.usable(device):
            return fused.FusedLayers
    from aermani.models.layers import ReferenceLayers

    return ReferenceLayers
