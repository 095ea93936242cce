"""The window group's schema: the window sizes a run chooses (plain Python: read by the config schemas before torch
is imported). The models see them as aermani.models.base.WindowSpec."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class WindowConfig:
    """The window group (conf/window): the sizes a run chooses. Ablate with window.history=5,10,20 (L);
    window.horizon must divide by the U-Net's downsampling. Evaluation uses it only with model=none (a checkpoint
    carries its own window)."""

    history: int = 10  # L: the window holds L+1 frames (zeta_j, tau_{j-1}), the last one "now"
    horizon: int = 8  # S: steps of H predicted
