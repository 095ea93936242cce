"""accel=auto|off, the speed wing's one user-facing switch (conf/accel/, schema AccelConfig).

auto (the default) leaves every speed setting as configured: the fastest forms that run here, the same functions as
the reference. off runs the models' own code where there is one: the reference layers in training
(model.config.train_path=reference) and the model's own reverse process for the validation and open-loop draws
(model.val_backend=eager, predictor.backend=eager, every predictor node, the training callbacks' too); the closed
loop's sampler then runs its lowering op by op (backend eager: no compiled code, no backend to build). off overrides
those settings; they stay, finer, for the benchmarks (experiments/bench_*.py) and are not part of the user's
interface.

Plain Python: the config schemas read AccelConfig before torch is imported.
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass

from omegaconf import DictConfig, OmegaConf

log = logging.getLogger(__name__)


class Accel(str, enum.Enum):
    auto = "auto"
    off = "off"


@dataclass
class AccelConfig:
    """The accel group's node: which of accel=auto|off was chosen (conf/accel/<mode>.yaml)."""

    mode: Accel = Accel.auto


# accel=off: (the key of a node that holds it, setting, value) for every node of the composed config
OFF = (("config", "train_path", "reference"),  # a diffusion model's config (model.config)
       ("model", "val_backend", "eager"),  # the training module's validation draws
       ("predictor", "backend", "eager"))  # every predictor node (the evaluation's, a training callback's)


def _nodes(node, path: tuple = ()):
    """(path, dict) of every mapping in a plain container, depth first."""
    if isinstance(node, dict):
        yield path, node
        for key, value in node.items():
            yield from _nodes(value, (*path, str(key)))


def apply_accel(cfg: DictConfig) -> list[str]:
    """Under accel=off, OFF's values written into `cfg` (a composed train or eval config) wherever its nodes hold
    those settings; the `key=value` overrides made, each stated in one log line. Under auto, nothing."""
    accel = cfg.get("accel")
    if accel is None or Accel(accel.mode) is Accel.auto:
        return []
    made = []
    for path, node in _nodes(OmegaConf.to_container(cfg, resolve=False)):
        for holder, key, value in OFF:
            if path[-1:] == (holder,) and key in node:
                OmegaConf.update(cfg, ".".join((*path, key)), value)
                made.append(f"{'.'.join((*path, key))}={value}")
    made.sort()
    log.info("accel=off: the reference paths (%s)", ", ".join(made) or "no setting to change")
    return made
