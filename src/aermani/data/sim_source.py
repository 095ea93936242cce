"""Simulated flights as a data source: generated on first use, then cached by the config that made them.

Cache layout: ``<data.root>/<key>/``, key = config.cache_key(c) (16 hex of sha256 over the generating config,
sim parameters resolved to the full SimParams), holding one dataset in the format of store.py. The same config
therefore finds its dataset again, and any change to what the arrays depend on makes a new entry. Two processes
generating one key both write; the second finds the first's entry and uses it.
"""

from __future__ import annotations

import errno
import os
import tempfile
import time
from pathlib import Path

from aermani.data import config as dcfg
from aermani.data import onpolicy
from aermani.data.store import DatasetError, FlightDataset, base_meta, load_dataset, remove_stale_tmp, write_dataset
from aermani.errors import UserError
from aermani.vehicle import arm_vehicle


def dataset_path(data_cfg) -> Path:
    """Where load_or_generate caches this config's simulated dataset."""
    c = with_sim_params(dcfg.resolve(data_cfg))
    return dcfg.resolve_root(c["root"]) / dcfg.cache_key(c)


def load_or_generate(data_cfg, generator=None, verbose: bool = False) -> FlightDataset:
    """The simulated dataset for this config: loaded from the cache, or generated (then cached) on first use.

    ``generator(c) -> (train, validation, info)`` replaces the simulator (tests, the benchmark flights)."""
    c = _sim_config(data_cfg)
    path = dcfg.resolve_root(c["root"]) / dcfg.cache_key(c)
    if path.exists() and not c["regenerate"]:
        return load_cached(path)
    if generator is None:
        if c["collection"] == "onpolicy":
            raise UserError(onpolicy.needs_generator(path))
        from aermani.data.collect import generate as generator
    check_payloads(c)
    check_writable(path.parent)
    remove_stale_tmp(path)
    t0 = time.perf_counter()
    train, validation, info = generator(c)
    meta = base_meta(c)
    meta.update(info)
    meta["generation_wall_s"] = time.perf_counter() - t0
    try:
        write_dataset(path, train, validation, meta, overwrite=bool(c["regenerate"]))
    except FileExistsError:  # another process finished the same dataset first: use theirs
        pass
    if verbose:
        print(f"dataset written to {path} in {meta['generation_wall_s']:.1f} s")
    return load_dataset(path)


def check_before_work(data_cfg) -> FlightDataset | None:
    """What can be refused without simulating: the cached dataset (verified in full, and returned), or, when there
    is none yet, the payloads and the folder it would be written to (None)."""
    c = _sim_config(data_cfg)
    path = dcfg.resolve_root(c["root"]) / dcfg.cache_key(c)
    if path.exists() and not c["regenerate"]:
        return load_cached(path)
    if c["collection"] == "onpolicy":
        raise UserError(onpolicy.needs_generator(path))
    check_payloads(c)
    check_writable(path.parent)
    return None


def load_cached(path) -> FlightDataset:
    """load_dataset for the cache: a damaged entry says how to rebuild it."""
    try:
        ds = load_dataset(path)
    except DatasetError as e:
        raise DatasetError(f"{e}; the cached dataset is damaged: rerun with data.regenerate=true to rebuild it") \
            from None
    arm = arm_vehicle()
    if ds.vehicle.mbar != arm.mbar:
        raise DatasetError(f"{path}: labelled with Mbar {list(ds.vehicle.mbar)}, the arm vehicle's is now "
                           f"{list(arm.mbar)} (conf/vehicle/arm.yaml): rerun with data.regenerate=true to relabel")
    return ds


def check_writable(folder: Path) -> None:
    """Refuse, before any flight is simulated, a dataset folder this process cannot create files in (probed by
    creating one: permission bits say nothing for root or on a read-only mount)."""
    folder = Path(folder)
    probe_at = next((p for p in (folder, *folder.parents) if p.exists()), None)
    try:
        if probe_at is None or not probe_at.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(probe_at))
        os.rmdir(tempfile.mkdtemp(prefix=".write-probe-", dir=probe_at))
    except OSError as e:
        raise UserError(f"data.root={folder}: cannot write a dataset there ({e.strerror or e}: {probe_at}); "
                        "choose a writable data.root") from None


def check_payloads(c: dict) -> None:
    """Payload conditions the simulated gripper can carry (sim.payload.max_mass), refused before any flight."""
    top = float(((c.get("sim") or {}).get("payload") or {}).get("max_mass", float("inf")))
    for key, masses in (("payloads_g", c["payloads_g"]), ("validation.payload_g", [c["validation"]["payload_g"]])):
        for m in masses:
            if float(m) / 1000.0 > top:
                raise UserError(f"data.{key} holds {m:g} g; allowed 0..{top * 1000:g} g (sim.payload.max_mass)")


def _sim_config(data_cfg) -> dict:
    c = dcfg.resolve(data_cfg)
    if c["source"] != "sim":
        raise ValueError(f"the simulator cache serves data source 'sim', got source={c['source']!r}")
    return with_sim_params(c)


def with_sim_params(c: dict) -> dict:
    """Resolve the sim parameter dict to the full SimParams (so `sim: null` and the explicit
    defaults share one cache entry), with physics_hz taken from the data config."""
    try:
        from aermani.sim.params import SimParams
    except ImportError:  # simulator not installed: keep the dict as given
        return c
    c = dict(c)
    sim = dict(c.get("sim") or {})
    sim["physics_hz"] = float(c["physics_hz"])
    c["sim"] = SimParams.from_dict(sim).to_dict()
    return c
