"""Generate (or find in the cache) the flight dataset that ``train.py`` would use, composed by Hydra from the same
config and overrides.

    python -m aermani.data.generate                                  # conf/data/sim.yaml + conf/sim/default.yaml
    aermani-generate data.flight_s=60 data.payloads_g=[0,400] data.seed=3 sim.effects.wind=true
    aermani-generate --config-dir my_conf data=my_data --root /scratch/datasets --force

Prints the dataset directory, its cache key, sample counts and the generation time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from aermani.config_files import CONF_DIR, check_user_config_dir
from aermani.conventions import to_plain
from aermani.data import config as dcfg


def build_cfg(overrides: list[str], config_dir: str | None = None) -> dict:
    """The resolved ``data`` node of train.py's config under these Hydra overrides; ``config_dir`` adds a folder of
    the user's own config groups to the search path (as ``--config-dir`` does for train.py)."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    if config_dir is not None and not Path(config_dir).is_dir():
        raise ValueError(f"--config-dir {config_dir} is not a folder")
    if config_dir is not None:
        check_user_config_dir(config_dir)
    extra = [f"hydra.searchpath=[file://{Path(config_dir).resolve()}]"] if config_dir else []
    try:
        with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
            cfg = compose("train", overrides=[*overrides, *extra])
        return to_plain(cfg.data)
    except (HydraException, OmegaConfBaseException) as e:
        raise ValueError(one_line(str(e))) from None


def one_line(hydra_message: str) -> str:
    """Hydra's multi-line composition error as one line: what is wrong and what is allowed (the option list joined
    with commas), without its search-path listing."""
    parts: list[str] = []
    for raw in hydra_message.split("Config search path:")[0].splitlines():
        line = raw.strip().rstrip(".")
        if not line:
            continue
        if parts and raw.startswith("\t"):
            parts[-1] += (" " if parts[-1].endswith(":") else ", ") + line
        else:
            parts.append(line)
    return "; ".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="aermani-generate", description=__doc__.split("\n")[0])
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of train.py's config, e.g. data.flight_s=60")
    ap.add_argument("--config-dir", help="a folder of your own config groups (e.g. data/my_data.yaml)")
    ap.add_argument("--root", help="dataset root (overrides the config's root)")
    ap.add_argument("--force", action="store_true", help="regenerate and atomically replace a cached dataset")
    args = ap.parse_args(argv)
    try:
        cfg = build_cfg(args.overrides, args.config_dir)
        if args.root:
            cfg["root"] = args.root
        if args.force:
            cfg["regenerate"] = True
        from aermani.data.sources import load

        t0 = time.perf_counter()
        ds = load(cfg)
        wall = time.perf_counter() - t0
        bench = None
        if dcfg.resolve(cfg)["source"] == "sim":  # the events and controller-shift flights (data/benchmark_flights.py)
            from aermani.data import benchmark_flights

            bench = benchmark_flights.load_or_generate(cfg)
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
    if bench is not None:
        print(f"benchmark {bench['path']}: events {len(bench['events']['t'])} samples, "
              f"shift {len(bench['shift']['t'])} samples")
    return 0


if __name__ == "__main__":
    sys.exit(main())
