"""What an artifact must satisfy before a model is built from it: finite weights and statistics, and a content
digest that still matches.

The digest (sha256 over the metadata and every weight's name, dtype, shape and bytes) is written with the artifact.
A file whose window, model name, config or weights were changed afterwards no longer matches it and is refused:
metadata that disagrees with the weights would otherwise run silently (an L = 10 model fed L = 5 windows). Files
written before the digest existed carry none and are only checked for finite values.
"""

from __future__ import annotations

import hashlib
import json
import math

import torch

from aermani.errors import UserError

DIGEST_KEY = "digest"
_HEADER = ("format", "model_name", "model_config", "spec", "normalizer", "meta")
# GPyTorch stores an unbounded constraint as an infinite bound: the one place a weight may be infinite.
_INFINITE_ALLOWED = ("_bound",)


def artifact_digest(d: dict) -> str:
    h = hashlib.sha256()
    header = {k: d.get(k) for k in _HEADER}
    h.update(json.dumps(header, sort_keys=True, separators=(",", ":"), default=str).encode())
    for name in sorted(d["state_dict"]):
        t = d["state_dict"][name].detach().cpu().contiguous()
        h.update(f"\n{name}|{t.dtype}|{tuple(t.shape)}\n".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def check_finite_weights(state_dict: dict, where: str, what: str = "weight") -> None:
    """Refuse a NaN (or, outside constraint bounds, an infinite) value, naming the tensor, the value and where."""
    for name, t in state_dict.items():
        if not (isinstance(t, torch.Tensor) and t.is_floating_point()):
            continue
        bad = torch.isnan(t) if name.endswith(_INFINITE_ALLOWED) else ~torch.isfinite(t)
        if bad.any():
            idx = tuple(int(i) for i in torch.nonzero(bad)[0]) if t.dim() else ()
            value = float(t[idx]) if idx else float(t)
            raise UserError(f"{where}: {what} {name!r} holds {value} at index {list(idx)}; a trained model's "
                            "weights are finite (the training diverged or the file is damaged): retrain, or use "
                            "an earlier checkpoint")


def check_normalizer(normalizer: dict, where: str) -> None:
    """Finite means, finite positive standard deviations."""
    for key, values in normalizer.items():
        for i, v in enumerate(values):
            v = float(v)
            if not math.isfinite(v) or (key.endswith("_std") and v <= 0):
                allowed = "a finite number > 0" if key.endswith("_std") else "a finite number"
                raise UserError(f"{where}: normalizer {key}[{i}] is {v}; allowed: {allowed} (the training set's "
                                "statistics: retrain on finite data)")


def check_integrity(d: dict, where: str) -> None:
    check_normalizer(d["normalizer"], where)
    check_finite_weights(d["state_dict"], where)
    stored = d.get(DIGEST_KEY)
    if stored is not None and stored != artifact_digest(d):
        spec = d.get("spec") or {}
        raise UserError(f"{where}: its metadata or weights were changed after it was written (content digest "
                        f"mismatch; it says model {d.get('model_name')!r}, L={spec.get('history')}, "
                        f"S={spec.get('horizon')}); use a file as a training run wrote it")
