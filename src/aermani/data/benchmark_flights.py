"""Benchmark validation flights beside the paper's 100 g lemniscate (Table I columns).

events : the training trajectory family (random sinusoids, the data config's ``trajectory`` section unless the
         flight names its own) flown by the data-collection PID, with grasps and releases of payload masses not in
         the training conditions (default 100 g and 300 g, attached in turn). The open-loop score over the windows
         within ``eval.event_window_s`` after each event (``event_window_mask``) is reported apart.
shift  : the paper's validation lemniscate with its payload, flown by the closed loop's adaptive sliding-mode
         controller (H_hat = the nominal prior or 0) instead of the PID, so a model that learned to predict the
         PID's next command loses that advantage here and one that learned the vehicle does not.

Configured under ``validation.benchmark`` of conf/data/sim.yaml. That sub-section does not enter the training set's
cache key (config.generating_part leaves it out), so the paper's dataset keeps its key and numbers; these flights
are cached as a dataset of their own, keyed by the whole generating config plus their section, with every check
and the atomic write of data/store.py. In that directory train.npz holds the events flight and validation.npz
the shift flight (``SPLIT_OF``). ``python -m aermani.data.generate`` builds both caches.
"""

from __future__ import annotations

import copy

import numpy as np

from aermani.data import config as dcfg

SPLIT_OF = {"events": "train", "shift": "validation"}
PRIORS = ("nominal", "zero")
# Bump when these flights change for the same config: it is in their cache key, not in the training set's.
VERSION = 2


def resolve(data_cfg) -> dict:
    """The data config (resolved; its schema, config.BenchmarkFlights, fills the defaults) with the benchmark
    flights checked and completed under ``benchmark_flights``, the key of their cache; one ValueError naming the
    bad value otherwise."""
    c = dcfg.resolve(data_cfg)
    # The same flights (and cache entry) whatever the training flights' protocol: Tables I and II score every
    # model on them (data/excitation.py).
    c["collection"] = "pid"
    b = copy.deepcopy(c["validation"]["benchmark"])
    ev, sh = b["events"], b["shift"]
    for name, f in b.items():
        if not float(f["duration_s"]) > 0:
            raise ValueError(f"validation.benchmark.{name}.duration_s must be > 0 s, got {f['duration_s']}")
    if not ev["payloads_g"] or any(not float(m) > 0 for m in ev["payloads_g"]):
        raise ValueError(f"validation.benchmark.events.payloads_g must list masses > 0 g, got {ev['payloads_g']}")
    for k in ("first_s", "hold_s"):
        lo, hi = (float(x) for x in ev[k])
        if not 0 < lo <= hi:
            raise ValueError(f"validation.benchmark.events.{k} must satisfy 0 < low <= high, got {ev[k]}")
    if sh["prior"] not in PRIORS:
        raise ValueError(f"validation.benchmark.shift.prior={sh['prior']!r}; allowed: {PRIORS}")
    if ev["trajectory"] is None:
        ev["trajectory"] = copy.deepcopy(c["trajectory"])
    if sh["trajectory"] is None:
        sh["trajectory"] = copy.deepcopy(c["validation"]["trajectory"])
    if sh["payload_g"] is None:
        sh["payload_g"] = c["validation"]["payload_g"]
    if float(sh["payload_g"]) < 0:
        raise ValueError(f"validation.benchmark.shift.payload_g must be >= 0 g, got {sh['payload_g']}")
    c["benchmark_flights"] = {**b, "version": VERSION}
    return c


def event_plan(rng: np.random.Generator, duration_s: float, first_s, hold_s, payloads_g) -> list[tuple]:
    """[(t, "attach", kg), (t, "release", kg), ...]: the masses attached in turn, each released before the next."""
    from aermani.data.collect import event_schedule

    out, k = [], 0
    for t, action in event_schedule(rng, duration_s, first_s, hold_s):
        kg = float(payloads_g[k % len(payloads_g)]) / 1000.0
        out.append((t, action, kg))
        k += action == "release"
    return out


def jobs(c: dict) -> list[dict]:
    """The two flights as collect.fly jobs (plain data), seeded from the data seed alone."""
    b = c["benchmark_flights"]
    ev, sh = b["events"], b["shift"]
    traj_seed, ev_seed, sim_seed = (int(x) for x in np.random.SeedSequence([int(c["seed"]), 20_000]).generate_state(3))
    tev = dict(ev["trajectory"])
    events = event_plan(np.random.default_rng(ev_seed), float(ev["duration_s"]), ev["first_s"], ev["hold_s"],
                        ev["payloads_g"])
    common = {"flight": 0, "chunk": 0, "t0": 0.0}
    out = [{**common, "split": "events", "duration_s": float(ev["duration_s"]), "payload_kg": 0.0,
            "attach_all": False, "events": events, "traj_kind": tev.pop("kind", "random"), "traj_kwargs": tev,
            "traj_seed": traj_seed, "sim_seed": sim_seed, "controller": "pid"}]
    tsh = dict(sh["trajectory"])
    sim_seed = int(np.random.SeedSequence([int(c["seed"]), 30_000]).generate_state(1)[0])
    out.append({**common, "split": "shift", "duration_s": float(sh["duration_s"]),
                "payload_kg": float(sh["payload_g"]) / 1000.0, "attach_all": True, "events": [],
                "traj_kind": tsh.pop("kind", "lemniscate"), "traj_kwargs": tsh, "traj_seed": 0, "sim_seed": sim_seed,
                "controller": "asmc", "asmc": dict(sh["controller"]), "prior": sh["prior"]})
    return out


def generate(c: dict) -> tuple[dict, dict, dict]:
    """Fly both flights: (events arrays, shift arrays, meta info), the generator load_or_generate expects."""
    import time

    from aermani.data.collect import add_labels, run_jobs

    js = jobs(c)
    t0 = time.perf_counter()
    results = run_jobs(js, c)
    out, info = {}, []
    for job, (log, (wall, cpu)) in zip(js, results):
        log["flight"] = np.zeros(len(log["t"]), dtype=np.int64)
        out[job["split"]] = add_labels(log, c, 0)
        info.append({k: job.get(k) for k in ("split", "duration_s", "payload_kg", "events", "traj_kind", "traj_seed",
                                             "sim_seed", "controller", "prior")} | {"wall_s": wall, "cpu_s": cpu})
    return out["events"], out["shift"], {"flights": info, "benchmark": {"split_of": SPLIT_OF},
                                         "seeds": {"seed": int(c["seed"])}, "flights_wall_s": time.perf_counter() - t0}


def load_or_generate(data_cfg, verbose: bool = False) -> dict:
    """{"events": arrays, "shift": arrays} from the cache, flown and cached on first use (sim source only)."""
    from aermani.data import sim_source

    c = resolve(data_cfg)
    if c["source"] != "sim":
        raise ValueError(f"benchmark flights need the simulator (data source 'sim'), got source={c['source']!r}")
    ds = sim_source.load_or_generate(c, generator=generate, verbose=verbose)
    return {"events": ds.train, "shift": ds.validation, "path": ds.path}


def event_indices(arrays: dict) -> np.ndarray:
    """Sample indices where the carried payload mass changes within a flight (a grasp or a release)."""
    m, f = np.asarray(arrays["payload_mass"]), np.asarray(arrays["flight"])
    return np.flatnonzero((np.diff(m) != 0) & (np.diff(f) == 0)) + 1


def event_window_mask(arrays: dict, ends: np.ndarray, window_s: float) -> np.ndarray:
    """Boolean mask over windows (current-frame indices ``ends``): True where the current frame lies in
    [t_event, t_event + window_s) of the latest event of the same flight."""
    if not float(window_s) > 0:
        raise ValueError(f"event window must be > 0 s, got {window_s}")
    ends = np.asarray(ends, dtype=np.int64)
    idx = event_indices(arrays)
    if len(idx) == 0:
        return np.zeros(len(ends), bool)
    t, f = np.asarray(arrays["t"], float), np.asarray(arrays["flight"])
    last = np.searchsorted(idx, ends, side="right") - 1
    ev = idx[np.clip(last, 0, None)]
    dt = t[ends] - t[ev]
    return (last >= 0) & (f[ev] == f[ends]) & (dt >= 0) & (dt < float(window_s))


def windows(data_cfg, L: int, S: int, window_s: float, extra: tuple[str, ...] = (), commands: bool = False) -> dict:
    """{"events": (frames, H, mask), "shift": (frames, H)}: every valid window of each flight, physical float64,
    the per-sample fields ``extra`` names appended to each frame (the oracle inputs, as the training windows have
    them); mask marks the events flight's windows within ``window_s`` after an event. ``commands``: also
    "tau": {"events": tau, "shift": tau}, the logged commands tau_t..tau_{t+S-1} (n, S, D) of the same windows (a
    control-affine residual is scored at them, models/residual_form.py)."""
    from aermani.data.windows import gather_tau, gather_windows, window_starts

    flights = load_or_generate(data_cfg)
    ev, sh = flights["events"], flights["shift"]
    ends_ev, ends_sh = window_starts(ev["segment"], L, S), window_starts(sh["segment"], L, S)
    out = {"events": (*gather_windows(ev, ends_ev, L, S, extra=extra), event_window_mask(ev, ends_ev, window_s)),
           "shift": gather_windows(sh, ends_sh, L, S, extra=extra)}
    if commands:
        out["tau"] = {"events": gather_tau(ev, ends_ev, S), "shift": gather_tau(sh, ends_sh, S)}
    return out
