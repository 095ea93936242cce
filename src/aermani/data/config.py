"""The data config: its schema (``DataConfig``, the data group's: conf/data/*.yaml state only what differs), validation,
cache key.

Everything that changes the generated arrays enters the cache key; keys that only change how the
data are served (NON_GENERATING) do not, so e.g. a new batch size reuses the cached dataset.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Union

from aermani.conventions import DATA_SCHEMA, check_rate_divides, to_plain
from aermani.data import excitation, onpolicy
from aermani.data.labels import check_derivative_cfg
from aermani.vehicle import arm_vehicle, vehicle_from_config

# Bump when the generator's output changes for the same config (invalidates caches).
GENERATOR_VERSION = 2
SOURCES = ("sim", "csv", "nanobench")
NON_GENERATING = ("root", "batch_size", "num_workers", "val_fraction", "split_seed", "processes", "regenerate",
                  "oracle_inputs", "split")
# Per-sample fields a data config may hand a model as extra frame inputs (oracle_inputs): the regime, which the
# paper's models must infer, given outright, for reference rows only.
ORACLE_FIELDS = ("vbat", "payload_mass", "attached")
# Numbers keep the type they are written with (300 vs 300.0): the cache key hashes them as given.
Num = Union[int, float]


@dataclass
class BenchmarkEventsFlight:
    """The training family (trajectory: null = the data's trajectory), flown by the PID, with grasps and releases of
    masses not in payloads_g, attached in turn."""

    duration_s: Num = 120
    payloads_g: List[Num] = field(default_factory=lambda: [100, 300])
    first_s: List[Num] = field(default_factory=lambda: [3.0, 6.0])  # first grasp, then toggle every hold_s (uniform)
    hold_s: List[Num] = field(default_factory=lambda: [5.0, 10.0])
    trajectory: Optional[Dict[str, Any]] = None


@dataclass
class BenchmarkShiftFlight:
    """The validation lemniscate with its payload, flown by the closed loop's ASMC, not the PID."""

    duration_s: Num = 60
    payload_g: Optional[Num] = None  # null = validation.payload_g
    trajectory: Optional[Dict[str, Any]] = None  # null = validation.trajectory
    prior: str = "nominal"  # ASMC's H_hat: nominal (first-principles prior, the controller-alone row) | zero
    controller: Dict[str, Any] = field(default_factory=dict)  # ASMCConfig overrides; control_hz = the data's


@dataclass
class BenchmarkFlights:
    """Extra open-loop flights (data/benchmark_flights.py), cached apart: not part of the training set's cache key."""

    events: BenchmarkEventsFlight = field(default_factory=BenchmarkEventsFlight)
    shift: BenchmarkShiftFlight = field(default_factory=BenchmarkShiftFlight)


@dataclass
class ValidationFlightConfig:
    """The open-loop validation flight: a lemniscate with the payload attached throughout."""

    payload_g: Num = 100
    duration_s: Num = 60
    trajectory: Dict[str, Any] = field(default_factory=lambda: {"kind": "lemniscate"})
    benchmark: BenchmarkFlights = field(default_factory=BenchmarkFlights)


@dataclass
class DerivativeConfig:
    """chi_ddot for H = tau - MBAR chi_ddot, per segment (labels.py)."""

    method: str = "savgol"  # savgol | central
    window: int = 21  # samples (0.21 s at 100 Hz)
    order: int = 3


@dataclass
class EventsConfig:
    """Pick-and-drop in the training flights: attach after first_s, then toggle every hold_s (uniform ranges)."""

    enabled: bool = True
    first_s: List[Num] = field(default_factory=lambda: [3.0, 10.0])
    hold_s: List[Num] = field(default_factory=lambda: [5.0, 20.0])


@dataclass
class ExciteConfig:
    """data.collection=excite: the modes of the sub-flights each payload condition is flown as, and their draws
    (data/excitation.py; the choices: docs/decisions.md). Enters the cache key only under excite."""

    modes: List[str] = field(default_factory=lambda: ["pid_gains", "pid_gains_chirp", "pid_gains_multisine", "asmc",
                                                      "asmc_multisine"])
    gain_range: List[Num] = field(default_factory=lambda: [0.7, 1.4])  # PID gain factors, log-uniform
    # peak per axis on top of the tracking command: x, y, z [N]; roll, pitch, yaw, a1, a2 [N m]
    amplitude: List[Num] = field(default_factory=lambda: [0.3, 0.3, 0.6, 0.1, 0.1, 0.02, 0.05, 0.05])
    freq_hz: List[Num] = field(default_factory=lambda: [0.2, 8.0])  # chirp sweep / multisine band
    multisine_terms: int = 8
    asmc_prior: str = "nominal"  # the ASMC-flown modes' H_hat: nominal (first-principles prior) | zero


@dataclass
class OnPolicyConfig:
    """data.collection=onpolicy: the rounds' predictors and the guards their flights are flown with
    (data/onpolicy.py; the flights: eval/onpolicy_flights.py). Enters the cache key only under onpolicy."""

    predictors: List[str] = field(default_factory=list)  # the predictor folders of rounds 0..r-1, in order
    # The closed loop's guards as Table II flies them (their defaults: eval.h_filter_hz, predictor.clip_frames_std)
    h_filter_hz: Optional[float] = 2.0
    clip_frames_std: Optional[float] = 4.0
    drop_before_failure_s: Num = 1.0  # a flight that fails keeps its samples up to this long before the failure
    flight_s: Optional[Num] = None  # each round flies the first flight_s of every training path (null: all of it)


def _random_trajectory() -> dict:
    """control/trajectories.py RandomSinusoidTrajectory kwargs."""
    return {"kind": "random", "n_terms": 3, "freq_hz": [0.03, 0.25], "angle_freq_hz": [0.03, 0.2], "blend_s": 4.0,
            "min_speed_bound": 1.8}


@dataclass
class DataConfig:
    """The data group's schema (conf/data): simulated flight data (paper "Data Collection" / "Model Validation",
    data/{collect,dataset}.py) or real logs (source: csv). Generated on first use and cached under
    <root>/<hash of every generating key and the sim parameters>; the keys in NON_GENERATING (marked "serving")
    only change how the data are served and do not enter the cache key."""

    source: str = "sim"  # one of SOURCES
    root: str = "outputs/datasets"  # relative: from $AERMANI_ROOT if set, else the working directory
    seed: int = 0
    # training flights: pid (the paper's PID cascade) | excite (ExciteConfig; excitation.py) | onpolicy (OnPolicyConfig)
    collection: str = "pid"
    excite: ExciteConfig = field(default_factory=ExciteConfig)
    onpolicy: OnPolicyConfig = field(default_factory=OnPolicyConfig)
    log_hz: Num = 100  # samples on disk (csv: the logs' rate, checked against their t column)
    control_hz: Num = 100  # PID cascade rate; a multiple of log_hz
    physics_hz: Num = 400  # overrides sim.physics_hz; a multiple of control_hz
    payloads_g: List[Num] = field(default_factory=lambda: [0, 200, 400])  # one training flight per payload
    # per payload condition (3 x 5 min at 100 Hz = 90,000 samples); k x 300: k times the paper's data (100x: 9M)
    flight_s: Num = 300
    segment_s: Num = 10  # train/val split unit; windows never cross a segment
    # >1: fly each condition as independent sub-flights (balances the pool; a worker holds one sub-flight)
    chunks_per_flight: int = 1
    processes: int = 2  # (serving) worker processes for the flights; results do not depend on it
    validation: ValidationFlightConfig = field(default_factory=ValidationFlightConfig)
    derivative: DerivativeConfig = field(default_factory=DerivativeConfig)
    events: EventsConfig = field(default_factory=EventsConfig)
    trajectory: Dict[str, Any] = field(default_factory=_random_trajectory)
    pid: Dict[str, Any] = field(default_factory=dict)  # PIDCascade kwargs (control/pid.py defaults)
    sim: Any = None  # (a mapping) the sim parameters (the shipped files: the sim group); null: SimParams'
    val_fraction: float = 0.2  # (serving) share of training segments held out for validation
    split_seed: Optional[int] = None  # (serving) null = seed
    batch_size: int = 256  # (serving)
    num_workers: int = 0  # (serving)
    regenerate: bool = False  # (serving) true: rebuild the cached dataset and replace it atomically
    path: Optional[str] = None  # source csv: a CSV file or a folder of *.csv, one flight per file
    validation_path: Optional[str] = None  # source csv: the open-loop validation flight; null: held-out segments
    split: Optional[str] = None  # source nanobench: which of data/nanobench_splits.py
    # (serving) per-sample fields given to the model as extra frame inputs: vbat (real logs), payload_mass, attached
    # (the regime outright: reference rows, open loop only)
    oracle_inputs: List[str] = field(default_factory=list)
    # The vehicle group (conf/vehicle, ${vehicle} in the YAML), a shipped vehicle's name, or null: the simulated arm.
    vehicle: Any = None
    # Set by data/benchmark_flights.py only: the resolved benchmark flights whose own cache this config keys.
    benchmark_flights: Optional[Dict[str, Any]] = None


def _merge(base: dict, over: dict) -> dict:
    """``over`` on top of ``base``, key by key; a trajectory of another kind replaces the base's kwargs whole."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        b = out.get(k)
        other_kind = (k == "trajectory" and isinstance(v, dict) and isinstance(b, dict)
                      and v.get("kind") != b.get("kind"))
        if isinstance(v, dict) and isinstance(b, dict) and b and not other_kind:
            out[k] = _merge(b, v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _check_types(c: dict) -> None:
    """Unknown keys and values of the wrong type, as one line naming the key (the schema is DataConfig)."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        OmegaConf.merge(OmegaConf.structured(DataConfig), c)
    except OmegaConfBaseException as e:
        key = getattr(e, "full_key", None) or "?"
        if "not in" in str(e):
            allowed = asdict(DataConfig())
            for part in key.split(".")[:-1]:
                allowed = allowed.get(part, {})
            raise ValueError(f"unknown data key {key!r}; allowed: {', '.join(allowed)}") from None
        raise ValueError(f"data.{key}: {str(e).splitlines()[0]}") from None


def resolve(cfg) -> dict:
    """Merge user cfg over DataConfig's defaults and validate; raises one clear ValueError on bad input."""
    c = _merge(asdict(DataConfig()), to_plain(cfg))
    _check_types(c)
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
    excitation.check(c)
    if c["source"] == "csv" and not c["path"]:
        raise ValueError("data source 'csv' needs path= (a CSV file or a folder of CSV files)")
    if c["source"] == "nanobench":
        if not c["path"]:
            raise ValueError("data source 'nanobench' needs path= (a folder of NanoBench logs, *.csv or *.csv.gz)")
        from aermani.data.nanobench_splits import check

        check(c["split"])
    bad = [k for k in c["oracle_inputs"] if k not in ORACLE_FIELDS]
    if bad or len(set(c["oracle_inputs"])) != len(c["oracle_inputs"]):
        raise ValueError(f"data.oracle_inputs={list(c['oracle_inputs'])}: each at most once, from "
                         f"{', '.join(ORACLE_FIELDS)}")
    vehicle = vehicle_from_config(c["vehicle"], "data.vehicle")
    if c["source"] == "sim" and vehicle != arm_vehicle():
        raise ValueError(f"vehicle={vehicle.name}: the simulator flies the arm vehicle only (conf/vehicle/arm.yaml); "
                         f"data of another vehicle come from its logs (data sources: {', '.join(SOURCES)})")
    c["vehicle"] = vehicle.as_dict()
    return c


def window_dims(c: dict) -> dict:
    """The WindowSpec widths of a resolved data config: its vehicle's, each frame one column wider per oracle
    input (appended after tau_prev)."""
    d = vehicle_from_config(c["vehicle"], "data.vehicle").window_dims()
    k = len(c.get("oracle_inputs") or ())
    return {"frame_dim": d["frame_dim"] + k, "h_dim": d["h_dim"], "extra_dim": k}


def generating_part(c: dict) -> dict:
    out = {k: v for k, v in c.items() if k not in NON_GENERATING}
    # The simulator flies the arm only (resolve refuses another vehicle), so the vehicle adds nothing to its key and
    # the simulated datasets keep theirs; sim_source.load_cached refuses an entry written with another arm Mbar.
    if out.get("source") == "sim":
        out.pop("vehicle", None)
    # The paper's protocol keeps the key it had before the options existed; each protocol keys its own section only.
    collection = out.get("collection", "pid")
    if collection == "pid":
        out.pop("collection", None)
    if collection != "excite":
        out.pop("excite", None)
    if collection == "onpolicy":
        out["onpolicy"] = onpolicy.key_part(out["onpolicy"])
    else:
        out.pop("onpolicy", None)
    # The benchmark flights are cached on their own (data/benchmark_flights.py): the training set keeps its key.
    if isinstance(out.get("validation"), dict):
        out["validation"] = {k: v for k, v in out["validation"].items() if k != "benchmark"}
    if out.get("benchmark_flights") is None:
        out.pop("benchmark_flights", None)
    return out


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
    """Relative roots are taken from $AERMANI_ROOT when set, else from the working directory (as the run folders:
    conf/paths/default.yaml), never from where the package is installed."""
    root = Path(root).expanduser()
    if root.is_absolute():
        return root
    return Path(os.environ.get("AERMANI_ROOT") or Path.cwd()) / root
