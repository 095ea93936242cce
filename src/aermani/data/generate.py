"""Generate (or find in the cache) the flight dataset of a data config, without Hydra.

    python -m aermani.data.generate                                  # conf/data/sim.yaml + conf/sim/default.yaml
    aermani-generate flight_s=60 payloads_g=[0,400] seed=3           # dotted key=value overrides (YAML values)
    aermani-generate --config my_data.yaml --sim-config my_sim.yaml --root /scratch/datasets --force

Prints the dataset directory, its cache key, sample counts and the generation time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import yaml

from aermani.data import config as dcfg


def _default(rel: str) -> Path | None:
    root = dcfg.project_root()
    p = (root / rel) if root else None
    return p if p is not None and p.is_file() else None


def _set(d: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    for k in keys[:-1]:
        if not isinstance(d.get(k), dict):
            d[k] = {}
        d = d[k]
    d[keys[-1]] = value


def build_cfg(config: str | None, sim_config: str | None, overrides: list[str]) -> dict:
    path = Path(config) if config else _default("conf/data/sim.yaml")
    cfg = {}
    if path is not None:
        if not path.is_file():
            raise ValueError(f"data config {path} does not exist")
        cfg = yaml.safe_load(path.read_text()) or {}
        cfg.pop("defaults", None)
    for o in overrides:
        if "=" not in o:
            raise ValueError(f"override {o!r} must look like key=value (dotted keys allowed)")
        k, v = o.split("=", 1)
        _set(cfg, k.strip(), yaml.safe_load(v))
    sim = cfg.get("sim")
    if sim is None or (isinstance(sim, str) and sim.startswith("${")):  # null or the Hydra interpolation ${sim}
        sp = Path(sim_config) if sim_config else _default("conf/sim/default.yaml")
        if sp is not None:
            if not sp.is_file():
                raise ValueError(f"sim config {sp} does not exist")
            cfg["sim"] = yaml.safe_load(sp.read_text()) or {}
    return cfg


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="aermani-generate", description=__doc__.split("\n")[0])
    ap.add_argument("overrides", nargs="*", help="dotted key=value overrides of the data config")
    ap.add_argument("--config", help="data config YAML (default: conf/data/sim.yaml of the checkout)")
    ap.add_argument("--sim-config", help="sim parameters YAML when the data config has sim: null "
                                         "(default: conf/sim/default.yaml)")
    ap.add_argument("--root", help="dataset root (overrides the config's root)")
    ap.add_argument("--force", action="store_true", help="regenerate and atomically replace a cached dataset")
    args = ap.parse_args(argv)
    try:
        cfg = build_cfg(args.config, args.sim_config, args.overrides)
        if args.root:
            cfg["root"] = args.root
        if args.force:
            cfg["regenerate"] = True
        from aermani.data.dataset import load_or_generate

        t0 = time.perf_counter()
        ds = load_or_generate(cfg)
        wall = time.perf_counter() - t0
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    m = ds.meta
    gen = m.get("generation_wall_s")
    print(f"dataset   {ds.path if ds.path else cfg.get('path')}")
    print(f"key       {m['cache_key']}   schema {m['schema']}   commit {m.get('git_commit')}")
    print(f"train     {len(ds.train['t'])} samples, {len(set(ds.train['segment'].tolist()))} segments, "
          f"{len(set(ds.train['flight'].tolist()))} flights")
    print(f"validation {len(ds.validation['t'])} samples")
    print(f"time      {wall:.1f} s" + (f" (generated in {gen:.1f} s)" if gen and wall > 0.5 * gen else " (cached)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
