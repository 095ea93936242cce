"""On-policy rounds (``data.collection=onpolicy``), DAgger-style: the data side.

Round 0 is the paper's PID training set (``collection: pid``). ``onpolicy.predictors`` lists the artifacts of rounds
0..r-1 (a run's ``predictor`` folder); the training set of round r is round r-1's plus one more flight of every
training path and payload condition of the PID set (the same trajectories, events and sensor seeds; its first
``onpolicy.flight_s`` when set), flown by the closed loop's ASMC with the last listed predictor as H_hat and the
guards set here. Those flights are flown by a
learned model, which this layer cannot load: ``python -m aermani.eval.onpolicy_flights`` generates them into the
cache; training then finds the entry by its key like any other. The labels are the PID set's (collect.add_labels).

A flight that leaves the flyable envelope (or whose command turns non-finite) is cut ``drop_before_failure_s`` before
the failure and the rest kept; the meta records each failure.

The key holds every predictor by the sha256 of its files, not its path: a retrained artifact makes a new dataset,
a moved one finds its own.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

ARTIFACT_FILES = ("config.json", "model.safetensors")  # a predictor folder (runtime/artifact.py's save_pretrained)


def check(c: dict) -> None:
    """Refuse a bad onpolicy section in one line naming the value and what is allowed."""
    o = c["onpolicy"]
    preds = list(o["predictors"])
    if not preds:
        raise ValueError("data.onpolicy.predictors=[]: list the predictor folders of rounds 0..r-1 (round 0 is "
                         "data.collection=pid)")
    for p in preds:
        missing = [f for f in ARTIFACT_FILES if not (Path(p) / f).is_file()]
        if missing:
            raise ValueError(f"data.onpolicy.predictors holds {p!r}: not a predictor folder (no "
                             f"{', '.join(missing)}); give a run's predictor folder")
    f = o["h_filter_hz"]
    if f is not None and not float(f) > 0:
        raise ValueError(f"data.onpolicy.h_filter_hz={f}: null or > 0 Hz")
    k = o["clip_frames_std"]
    if k is not None and not float(k) > 0:
        raise ValueError(f"data.onpolicy.clip_frames_std={k}: null or > 0")
    if o["flight_s"] is not None and not 0 < float(o["flight_s"]) <= float(c["flight_s"]):
        raise ValueError(f"data.onpolicy.flight_s={o['flight_s']}: null or in (0, data.flight_s = {c['flight_s']}] s")
    if not float(o["drop_before_failure_s"]) >= 0:
        raise ValueError(f"data.onpolicy.drop_before_failure_s={o['drop_before_failure_s']}: must be >= 0 s")


def predictor_digest(path) -> str:
    """16 hex of sha256 over a predictor folder's files (names and bytes)."""
    h = hashlib.sha256()
    for name in ARTIFACT_FILES:
        h.update(name.encode() + b"\n")
        h.update((Path(path) / name).read_bytes())
    return h.hexdigest()[:16]


def key_part(o: dict) -> dict:
    """The onpolicy section as it enters the cache key: the predictors by digest, the rest as given."""
    return {**o, "predictors": [predictor_digest(p) for p in o["predictors"]]}


def previous_round(c: dict) -> dict:
    """The data config of the round before (the last predictor dropped; round 0: collection pid)."""
    preds = list(c["onpolicy"]["predictors"])[:-1]
    return {**c, "onpolicy": {**c["onpolicy"], "predictors": preds}, "collection": "onpolicy" if preds else "pid"}


def needs_generator(path) -> str:
    """The refusal for a missing on-policy dataset where no learned model can be flown (the data layer)."""
    return (f"data.collection=onpolicy: no cached dataset at {path}; its flights are flown by learned models, "
            "so generate it first: python -m aermani.eval.onpolicy_flights <the same data overrides>")
