"""The dataset a data config names, from the source module its ``source`` key picks (config.SOURCES).

A new source is a module returning a store.FlightDataset (as logs.py does) and one branch in each function here.
"""

from __future__ import annotations

from aermani.data import config as dcfg
from aermani.data import logs, sim_source
from aermani.data.store import FlightDataset


def load(data_cfg, generator=None, verbose: bool = False) -> FlightDataset:
    """The dataset for this config. source=sim: the simulator cache (generated on first use; ``generator`` replaces
    the simulator). source=csv: the logs, read every time (the CSV files are the source of truth)."""
    c = dcfg.resolve(data_cfg)
    if c["source"] == "csv":
        return logs.load_csv_dataset(c)
    return sim_source.load_or_generate(c, generator=generator, verbose=verbose)


def check_before_work(data_cfg) -> None:
    """Everything about the data that can be refused without simulating or training: the config, the cached
    dataset (verified in full), the CSV logs, or where a new dataset would be written."""
    c = dcfg.resolve(data_cfg)
    if c["source"] == "csv":
        logs.load_csv_dataset(c)
    else:
        sim_source.check_before_work(c)
