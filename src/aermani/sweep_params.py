"""What a multirun sweeps, settled before its first job (a Hydra callback, conf/hydra/default.yaml).

``on_multirun_start`` gets the composed config before Hydra builds the sweeper from it, so it can (1) give a sweep
whose config lists ``search_spaces`` per model family (hparams_search=optuna) the chosen model's space as its
``hydra.sweeper.params``, and (2) refuse, in one line, a swept key that the composed config does not have (say
``model.config.embed_dim`` with ``model=mlp``), which otherwise failed every trial with Hydra's "not in struct"."""

from __future__ import annotations

import sys

from hydra.experimental.callback import Callback
from omegaconf import OmegaConf, open_dict, read_write

from aermani.conventions import to_plain

# keys a sweep may set that are config groups or added with `+`, not values of the composed config
_GROUP_OR_NEW = ("+", "~")


def search_space(config) -> dict | None:
    """The chosen model's search space when the config lists them per family; None when it lists none."""
    spaces = config.get("search_spaces")
    if spaces is None:
        return None
    name = (config.get("model") or {}).get("name")
    if name not in spaces:
        raise ValueError(f"no search space for model={name}; this sweep has one for {', '.join(spaces)} "
                         f"(add search_spaces.{name} to its config)")
    return to_plain(spaces[name])


def unknown_keys(config, params: dict) -> list[str]:
    """Swept keys that name neither a value of the composed config nor a config group it chose."""
    choices = config.hydra.runtime.choices if "runtime" in config.hydra else {}
    bad = []
    for key in params:
        if key.startswith(_GROUP_OR_NEW) or key in choices:
            continue
        if OmegaConf.select(config, key, default=_ABSENT) is _ABSENT:
            bad.append(key)
    return bad


_ABSENT = object()


def _refuse(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


class SweepParams(Callback):
    def on_multirun_start(self, config, **kwargs) -> None:
        try:
            space = search_space(config)
        except ValueError as e:
            _refuse(str(e))
        if space is not None:  # keys the command line adds to hydra.sweeper.params go on top of the space
            given = config.hydra.sweeper.get("params")
            extra = to_plain(given)  # {} when the command line adds none
            with read_write(config.hydra), open_dict(config.hydra):
                config.hydra.sweeper.params = {**space, **extra}
        params = config.hydra.sweeper.get("params") or {}
        bad = unknown_keys(config, params)
        if bad:
            name = (config.get("model") or {}).get("name")
            has = ", ".join(f"model.config.{k}" for k in (config.get("model") or {}).get("config") or {})
            _refuse(f"the sweep sets {', '.join(bad)}, which model={name} does not have (its options: {has}); "
                    f"sweep keys of the chosen model")
