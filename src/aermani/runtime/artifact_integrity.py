"""What an artifact must satisfy before a model is built from it: fields of the right types, finite weights and
statistics, and a content digest that still matches.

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
HEADER_KEYS = ("format", "model_name", "model_config", "spec", "normalizer", "meta")
FIELD_TYPES = {"format": str, "model_name": str, "model_config": dict, "spec": dict, "normalizer": dict, "meta": dict,
               "state_dict": dict}
NORMALIZER_KEYS = ("frame_mean", "frame_std", "h_mean", "h_std")
# GPyTorch stores an unbounded constraint as an infinite bound: the one place a weight may be infinite.
_INFINITE_ALLOWED = ("_bound",)


def artifact_digest(d: dict) -> str:
    h = hashlib.sha256()
    header = {k: d.get(k) for k in HEADER_KEYS}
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


def check_fields(d: dict, where: str) -> None:
    """Every field present and of the type it must have, every weight a tensor."""
    missing = [k for k in FIELD_TYPES if k not in d]
    if missing:
        raise UserError(f"{where}: the artifact lacks the field(s) {missing}: not written by aermani")
    for key, kind in FIELD_TYPES.items():
        if not isinstance(d[key], kind):
            raise UserError(f"{where}: field {key!r} is a {type(d[key]).__name__}; allowed: a "
                            f"{'JSON object' if kind is dict else kind.__name__}")
    for name, t in d["state_dict"].items():
        if not isinstance(t, torch.Tensor):
            raise UserError(f"{where}: weight {name!r} is a {type(t).__name__}; allowed: a tensor")


def check_normalizer(normalizer: dict, where: str) -> None:
    """Exactly the four statistics, each a list of finite numbers, the standard deviations > 0."""
    if sorted(normalizer) != sorted(NORMALIZER_KEYS):
        raise UserError(f"{where}: normalizer has the keys {sorted(normalizer)}; allowed: exactly "
                        f"{list(NORMALIZER_KEYS)}")
    for key, values in normalizer.items():
        if not isinstance(values, (list, tuple)) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            raise UserError(f"{where}: normalizer {key} is {str(values)[:80]}; allowed: a list of numbers")
        for i, v in enumerate(values):
            v = float(v)
            if not math.isfinite(v) or (key.endswith("_std") and v <= 0):
                allowed = "a finite number > 0" if key.endswith("_std") else "a finite number"
                raise UserError(f"{where}: normalizer {key}[{i}] is {v}; allowed: {allowed} (the training set's "
                                "statistics: retrain on finite data)")


def check_integrity(d: dict, where: str) -> None:
    check_fields(d, where)
    check_normalizer(d["normalizer"], where)
    check_finite_weights(d["state_dict"], where)
    stored = d.get(DIGEST_KEY)
    if stored is not None and stored != artifact_digest(d):
        spec = d.get("spec") or {}
        raise UserError(f"{where}: its metadata or weights were changed after it was written (content digest "
                        f"mismatch; it says model {d.get('model_name')!r}, L={spec.get('history')}, "
                        f"S={spec.get('horizon')}); use a file as a training run wrote it")
