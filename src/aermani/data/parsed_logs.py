"""A disk cache of what a log reader made of its files, so that the many short processes of a benchmark parse a
release's logs once instead of once each (seconds of CPU a process: gzip and text parsing).

An entry is a folder ``<root>/parsed-logs/<16 hex>/`` named by a digest of the reader's key (its files' paths and
every setting it reads), of the logs' bytes and of the reader's own source files, so a changed log, setting or
reader misses and reads the logs again: the logs stay the source of truth (hashing 50 MB costs about 0.1 s). It
holds ``arrays.npz`` (uncompressed .npy members ``<flight>/<field>``) and ``index.json`` (each flight's key, info
and fields, and the names of the logs the reader skipped). Written as a whole folder (atomic_files.atomic_directory);
read without pickle; an entry that does not read back is ignored with one warning and rewritten.
"""

from __future__ import annotations

import hashlib
import json
import logging
import zipfile
from pathlib import Path

import numpy as np

from aermani.atomic_files import atomic_directory

log = logging.getLogger(__name__)

Flights = dict[str, tuple[dict, dict]]  # key -> (arrays, info)


def entry(root: Path, key: str, logs: list[Path], readers: tuple[Path, ...]) -> Path:
    """The folder that caches the reading described by ``key`` of the ``logs`` (by their bytes) with the code in
    ``readers``."""
    h = hashlib.sha256(key.encode())
    for f in (*logs, *readers):
        h.update(hashlib.sha256(Path(f).read_bytes()).digest())
    return Path(root) / "parsed-logs" / h.hexdigest()[:16]


def load(folder: Path) -> tuple[Flights, list[str]] | None:
    """(flights, skipped names) of an entry; None when there is none or it does not read back."""
    index_file, arrays_file = folder / "index.json", folder / "arrays.npz"
    if not index_file.is_file():
        return None
    try:
        index = json.loads(index_file.read_text())
        with np.load(arrays_file, allow_pickle=False) as z:
            flights = {f["key"]: ({field: z[f"{i}/{field}"] for field in f["fields"]}, f["info"])
                       for i, f in enumerate(index["flights"])}
        return flights, list(index["skipped"])
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as e:
        log.warning("parsed-log cache %s does not read back (%s: %s); reading the logs again", folder,
                    type(e).__name__, e)
        return None


def save(folder: Path, flights: Flights, skipped: list[str]) -> None:
    """Write an entry whole (a crash leaves no partial entry under its name); none when an info would not read back
    equal."""
    index = {"flights": [{"key": k, "info": info, "fields": sorted(arrays)} for k, (arrays, info) in flights.items()],
             "skipped": list(skipped)}
    text = json.dumps(index, sort_keys=True, default=str)
    if json.loads(text) != index:  # an info value JSON does not give back as it was (a date, a tuple): no entry
        log.info("parsed-log cache: not written (a flight's info does not round-trip through JSON)")
        return
    members = {f"{i}/{field}": arrays[field] for i, (arrays, _) in enumerate(flights.values()) for field in arrays}
    with atomic_directory(folder) as tmp:
        np.savez(tmp / "arrays.npz", **members)
        (tmp / "index.json").write_text(text)
