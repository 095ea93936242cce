"""The dataset a data config names, from the source module its ``source`` key picks (config.SOURCES).

A new source is a module returning a store.FlightDataset (as logs.py does), its name in config.SOURCES and one entry
in ``READERS`` here (sources read every time: their files are the source of truth) or, like the simulator, a cache.
"""

from __future__ import annotations

from aermani.data import config as dcfg
from aermani.data import logs, nanobench, sim_source
from aermani.data.store import FlightDataset

# Sources whose files are read on every load (a reader may cache what it parsed, keyed by those files; the
# simulator's flights are generated once and cached by their config instead).
READERS = {"csv": logs.load_csv_dataset, "nanobench": nanobench.load_nanobench_dataset}
# What a reader is told when it checks the data before any work: a refused run writes nothing, not even a cache.
CHECK_OPTIONS = {"nanobench": {"write_cache": False}}


def load(data_cfg, generator=None, verbose: bool = False) -> FlightDataset:
    """The dataset for this config. source=sim: the simulator cache (generated on first use; ``generator`` replaces
    the simulator). Other sources: their files, read every time."""
    c = dcfg.resolve(data_cfg)
    if c["source"] in READERS:
        return READERS[c["source"]](c)
    return sim_source.load_or_generate(c, generator=generator, verbose=verbose)


def check_before_work(data_cfg) -> FlightDataset | None:
    """Everything about the data that can be refused without simulating or training: the config, the cached
    dataset (verified in full), the logs, or where a new dataset would be written. Returns the dataset when it
    exists already (None: the simulator will generate it)."""
    c = dcfg.resolve(data_cfg)
    if c["source"] in READERS:
        return READERS[c["source"]](c, **CHECK_OPTIONS.get(c["source"], {}))
    return sim_source.check_before_work(c)
