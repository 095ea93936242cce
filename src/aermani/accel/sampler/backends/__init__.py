"""The fast sampler's backends: one module each, registered here by name (module:class, imported on first use so
an optional dependency costs nothing until its backend is asked for)."""

from __future__ import annotations

import functools
import importlib
import logging

from aermani.accel.sampler.backends.base import Backend

BACKENDS = {
    "eager": "aermani.accel.sampler.backends.eager:EagerBackend",
    "torchscript": "aermani.accel.sampler.backends.torchscript:TorchScriptBackend",
    "compile": "aermani.accel.sampler.backends.compile:CompileBackend",
    "onnx": "aermani.accel.sampler.backends.onnx_rt:OnnxBackend",
    "native": "aermani.accel.sampler.backends.native:NativeBackend",
}
# backend="auto" takes the first of these that runs the lowering asked for and is available here, fastest first.
# onnx and compile are left out: each takes seconds to build per predictor, more than it saves over a closed-loop
# table, and compile needs the C++ compiler whose absence is the reason to fall back (timings: docs/decisions.md,
# "backend=auto").
AUTO_ORDER = ("native", "torchscript", "eager")
log = logging.getLogger(__name__)


def check_name(name: str) -> None:
    """Refuse an unknown backend name without importing any backend."""
    if name != "auto" and name not in BACKENDS:
        raise ValueError(f"predictor.backend={name!r}; allowed: 'auto' or one of {', '.join(BACKENDS)}")


def backend_class(name: str) -> type[Backend]:
    if name not in BACKENDS:
        raise ValueError(f"backend must be 'auto' or one of {tuple(BACKENDS)}, got {name!r}")
    module, attr = BACKENDS[name].split(":")
    return getattr(importlib.import_module(module), attr)


def _runs(names, lowering: str) -> str:
    return ", ".join(repr(n) for n in names if lowering in backend_class(n).lowerings)


def resolve(name: str, lowering: str | None = None) -> tuple[str, type[Backend]]:
    """(name, class) of the backend to build; 'auto' picks one (see AUTO_ORDER). lowering None: any."""
    if name == "auto":
        return auto(lowering)
    cls = backend_class(name)
    if lowering is not None and lowering not in cls.lowerings:
        raise ValueError(f"lowering={lowering!r} needs backend {_runs(BACKENDS, lowering)}; backend {name!r} runs "
                         f"{', '.join(map(repr, cls.lowerings))}")
    return name, cls


@functools.cache
def auto(lowering: str | None = None) -> tuple[str, type[Backend]]:
    """The first available backend of AUTO_ORDER for the lowering, stated in one log line (once per process)."""
    skipped = []
    for name in AUTO_ORDER:
        cls = backend_class(name)
        if lowering is not None and lowering not in cls.lowerings:
            continue
        why = cls.unavailable()
        if why is None:
            log.info("predictor backend: %s (auto%s)", name, "".join(f"; {s}" for s in skipped))
            return name, cls
        skipped.append(f"{name} unavailable: {why}")
    raise RuntimeError(f"no backend available for lowering={lowering!r}: {'; '.join(skipped)}")
