"""The evaluation seam: a runner, named by its config node's ``_target_``, evaluates one predictor.

A config node (conf/eval/<name>.yaml: its schema's ``_target_`` and settings, and the configs it evaluates with,
wired in by interpolation) builds its runner alone: ``build_runner(cfg.eval, out_dir=...)`` in evaluate.py, the
same call on the training callback's node (training/closed_loop_score.py). Building refuses bad settings (one
UserError naming the value), once, before any work. A runner has

- ``name``: the evaluation's name (the prefix of its metrics, the run folder's name);
- ``check(predictor)``: refuses, before any flight or scoring, a predictor it cannot evaluate;
- ``run(predictor) -> dict``: the flat metrics (name -> number), its files written into ``out_dir`` if it has one.

``predictor`` is a checkpoint as loaded once by the caller (runtime.artifact.Artifact) or None (the controller
alone, model=none); each runner wraps it in what it drives: a batch predictor for the open loop, one online
predictor per flight worker for the closed loop. Another evaluation is a class with these three members and a YAML
file naming it (``_target_: my_package.MyRunner``, in a ``--config-dir`` folder's eval/).
"""

from __future__ import annotations

import importlib
from typing import Protocol

from aermani.errors import UserError

SHIPPED = ("aermani.eval.open_loop.OpenLoopRunner", "aermani.eval.closed_loop.ClosedLoopRunner")


class Runner(Protocol):
    name: str

    def check(self, predictor) -> None: ...

    def run(self, predictor) -> dict: ...


def runner_class(target, where: str = "eval"):
    """The class ``target`` names; UserError when it cannot be imported or is not a runner."""
    module, _, attr = str(target).rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError) as exc:
        raise UserError(f"{where}._target_={target!r} cannot be imported ({type(exc).__name__}: {exc}); the shipped "
                        f"runners: {', '.join(SHIPPED)}") from None
    missing = [m for m in ("check", "run") if not callable(getattr(cls, m, None))]
    if missing:
        raise UserError(f"{where}._target_={target!r} is not a runner: it has no {' or '.join(missing)} method; the "
                        f"shipped runners: {', '.join(SHIPPED)}")
    return cls


def build_runner(node, where: str = "eval", **kwargs) -> Runner:
    """The runner ``node`` names, built with its settings and ``kwargs`` (out_dir, ...). Every refusal is one
    UserError naming the key or value: a missing or bad ``_target_``, a setting the runner refuses."""
    import hydra
    from hydra.errors import InstantiationException

    target = node.get("_target_") if node is not None else None
    if not target:
        raise UserError(f"{where} names no runner (_target_); the shipped runners: {', '.join(SHIPPED)}")
    runner_class(target, where)
    try:
        return hydra.utils.instantiate(plain_node(node), _convert_="all", **kwargs)
    except InstantiationException as exc:
        cause = exc.__cause__
        if isinstance(cause, ValueError):  # the runner's own refusal names the setting
            raise (cause if isinstance(cause, UserError) else UserError(str(cause))) from None
        if isinstance(cause, TypeError):  # a setting the class does not take
            raise UserError(f"{where}._target_={target!r} refuses its settings: {cause}") from None
        raise


def plain_node(node) -> dict:
    """The node as plain containers, each entry converted on its own: OmegaConf 2.3 leaves the Union-typed items of
    a list as nodes when it converts a container through an interpolation (``data: ${data}``), Hydra's instantiate
    included, but not when it converts the interpolated node itself."""
    from omegaconf import OmegaConf

    if not OmegaConf.is_config(node):
        return dict(node)
    out = {}
    for key in node:
        value = node[key]
        out[key] = OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value
    return out
