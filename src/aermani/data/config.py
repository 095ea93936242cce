"""The data config: defaults (mirroring conf/data/sim.yaml), validation, cache key.

Everything that changes the generated arrays enters the cache key; keys that only change how the
data are served (NON_GENERATING) do not, so e.g. a new batch size reuses the cached dataset.
"""

from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path

from aermani.conventions import DATA_SCHEMA, check_rate_divides
from aermani.data.labels import check_derivative_cfg

# Bump when the generator's output changes for the same config (invalidates caches).
GENERATOR_VERSION = 2
SOURCES = ("sim", "csv")
NON_GENERATING = ("root", "batch_size", "num_workers", "val_fraction", "split_seed", "processes", "regenerate",
                  "pin_memory")

DEFAULTS = {
    "source": "sim",
    "root": "outputs/datasets",
    "seed": 0,
    "log_hz": 100,
    "control_hz": 100,
    "physics_hz": 400,
    "payloads_g": [0, 200, 400],
    "flight_s": 300.0,
    "segment_s": 10.0,
    "chunks_per_flight": 1,
    "processes": 2,
    "validation": {"payload_g": 100, "duration_s": 60.0, "trajectory": {"kind": "lemniscate"}},
    "derivative": {"method": "savgol", "window": 21, "order": 3},
    "events": {"enabled": True, "first_s": [3.0, 10.0], "hold_s": [5.0, 20.0]},
    "trajectory": {"kind": "random"},
    "pid": {},
    "sim": None,
    "val_fraction": 0.2,
    "split_seed": None,
    "batch_size": 256,
    "num_workers": 0,
    "regenerate": False,
    "path": None,
    "validation_path": None,
}


def to_plain(cfg) -> dict:
    """OmegaConf/DictConfig or mapping -> plain dict (resolved)."""
    if cfg is None:
        return {}
    try:
        from omegaconf import DictConfig, OmegaConf

        if isinstance(cfg, DictConfig):
            return OmegaConf.to_container(cfg, resolve=True)
    except ImportError:  # pragma: no cover
        pass
    return copy.deepcopy(dict(cfg))


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and out[k]:
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def resolve(cfg) -> dict:
    """Merge user cfg over DEFAULTS and validate; raises one clear ValueError on bad input."""
    c = _merge(DEFAULTS, to_plain(cfg))
    if c["source"] not in SOURCES:
        raise ValueError(f"unknown data source {c['source']!r}; allowed: {', '.join(SOURCES)}")
    check_rate_divides(float(c["control_hz"]), float(c["log_hz"]), "control_hz", "log_hz")
    check_rate_divides(float(c["physics_hz"]), float(c["control_hz"]), "physics_hz", "control_hz")
    masses = list(c["payloads_g"]) + [c["validation"]["payload_g"]]
    for m in masses:
        if float(m) < 0:
            raise ValueError(f"payload masses must be >= 0 g, got {m} (payloads_g={c['payloads_g']}, "
                             f"validation.payload_g={c['validation']['payload_g']})")
    if c["source"] == "sim" and not c["payloads_g"]:
        raise ValueError("payloads_g must list at least one payload condition")
    for k in ("flight_s", "segment_s"):
        if float(c[k]) <= 0:
            raise ValueError(f"{k} must be > 0 s, got {c[k]}")
    if float(c["validation"]["duration_s"]) < 0:
        raise ValueError(f"validation.duration_s must be >= 0, got {c['validation']['duration_s']}")
    if int(c["chunks_per_flight"]) < 1:
        raise ValueError(f"chunks_per_flight must be >= 1, got {c['chunks_per_flight']}")
    if not 0.0 <= float(c["val_fraction"]) < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {c['val_fraction']}")
    if int(c["batch_size"]) <= 0:
        raise ValueError(f"batch_size must be > 0, got {c['batch_size']}")
    if int(c["num_workers"]) < 0:
        raise ValueError(f"num_workers must be >= 0, got {c['num_workers']}")
    if int(c["processes"]) < 1:
        raise ValueError(f"processes must be >= 1, got {c['processes']}")
    d = c["derivative"]
    check_derivative_cfg(d["method"], d.get("window", 21), d.get("order", 3))
    lo, hi = c["events"]["hold_s"]
    if not 0 < float(lo) <= float(hi):
        raise ValueError(f"events.hold_s must satisfy 0 < low <= high, got {c['events']['hold_s']}")
    if c["source"] == "csv" and not c["path"]:
        raise ValueError("data source 'csv' needs path= (a CSV file or a folder of CSV files)")
    return c


def generating_part(c: dict) -> dict:
    return {k: v for k, v in c.items() if k not in NON_GENERATING}


def cache_key(c: dict) -> str:
    """16 hex chars of sha256 over the canonical JSON of the generating config."""
    blob = json.dumps({"schema": DATA_SCHEMA, "generator": GENERATOR_VERSION, "cfg": generating_part(c)},
                      sort_keys=True, separators=(",", ":"), default=float)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def project_root() -> Path | None:
    """The source checkout (directory holding pyproject.toml above this file), if any."""
    for p in Path(__file__).resolve().parents:
        if (p / "pyproject.toml").is_file():
            return p
    return None


def resolve_root(root: str | Path) -> Path:
    """Relative roots are taken from the repository root (so the cache is shared whatever the
    working directory), or from the working directory for an installed package."""
    root = Path(root).expanduser()
    if root.is_absolute():
        return root
    base = project_root() or Path.cwd()
    return base / root
