"""On-policy rounds (``data.collection=onpolicy``, data/onpolicy.py): fly the learned closed loop on the training
paths and cache round r's training set.

    python -m aermani.eval.onpolicy_flights data.collection=onpolicy data.onpolicy.predictors=[<round0>/predictor]
    python -m aermani.eval.onpolicy_flights data.collection=onpolicy 'data.onpolicy.predictors=[<r0>,<r1>]' \
        data.root=...

Round r's set is round r-1's (loaded from the cache, or generated first the same way; round 0 is the PID set,
generated as train.py would) plus every training job of the PID protocol (collect._jobs: the same paths, payload
conditions, events and sensor seeds) flown once more by the closed loop's ASMC at the data control rate with the
last predictor as H_hat, handed over as in Table II (eval/handover.py: the nominal stand-in until the buffer is full,
the H_hat filter at ``onpolicy.h_filter_hz``, the input clip at ``onpolicy.clip_frames_std``), labelled by the same
function as the PID flights (collect.add_labels). The new flights get flight ids after the set's last and segment
ids after its last; the validation flight is the PID set's. A flight that fails is cut before the failure
(collect.fly's outcome); the meta's ``flights`` entries say which, when and why.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from aermani.data import collect, onpolicy, sim_source
from aermani.data import config as dcfg
from aermani.eval.closed_loop import ClosedLoopConfig, check_flies_in_sim
from aermani.eval.handover import FrameFeed, HandoverPolicy
from aermani.runtime.predictor_options import PredictorOptions


def learned_controller(predictor, h_filter_hz):
    """collect.fly's controller factory: the ASMC with ``predictor``'s H_hat as the closed loop hands it over."""
    loop = ClosedLoopConfig.__dataclass_fields__  # the hand-over's defaults, as Table II flies them

    def make(job, c, params, dt_c):
        predictor.reset()
        policy = HandoverPolicy(predictor, params, loop["h_prior"].default, loop["prefill"].default,
                                loop["prefill_min_z"].default, h_filter_hz, float(c["control_hz"]))
        feed = FrameFeed(predictor, loop["frame_tau"].default)
        step = [0]

        def h_source(chi, chi_dot, chi_ddot_d, tau_held):
            feed.push(chi, chi_dot, tau_held)
            h = policy.h_hat(step[0] * dt_c, chi, chi_ddot_d)
            step[0] += 1
            return h

        return collect.asmc_controller(c, params, {}, h_source)

    return make


def load_predictor(path, o: dict):
    """The round's OnlinePredictor with the guards of ``o`` (the onpolicy section); refused if it cannot fly here."""
    from aermani.errors import UserError
    from aermani.runtime.artifact import load_artifact
    from aermani.runtime.online import OnlinePredictor

    art = load_artifact(path)
    check_flies_in_sim(art.vehicle, f"data.onpolicy.predictors' {path}")
    if art.model.affine:
        raise UserError(f"data.onpolicy.predictors holds {path}: a control-affine model "
                        "(model.config.residual=affine); on-policy flights fly a plain H_hat only")
    options = PredictorOptions(clip_frames_std=o["clip_frames_std"]).online_kwargs()
    return OnlinePredictor(art, **options)


def generate(c: dict) -> tuple[dict, dict, dict]:
    """sim_source.load_or_generate's generator for a resolved onpolicy config: (train, validation, info)."""
    o = c["onpolicy"]
    before = {**onpolicy.previous_round(c), "regenerate": False}
    # round 0 (the PID set) is the simulator's own generation; a later round is this one's
    base = sim_source.load_or_generate(before, generator=generate if before["collection"] == "onpolicy" else None)
    pid_c = {**c, "collection": "pid"}
    jobs = [j for j in collect._jobs(pid_c) if j["split"] == "train"]
    if o["flight_s"] is not None:  # the first flight_s of each path (its sub-flights in order, as the PID set's)
        jobs = [{**j, "duration_s": min(float(j["duration_s"]), float(o["flight_s"]) - float(j["t0"]))}
                for j in jobs if float(j["t0"]) < float(o["flight_s"])]
    path = o["predictors"][-1]
    make = learned_controller(load_predictor(path, o), o["h_filter_hz"])
    first_flight = int(base.train["flight"].max()) + 1
    seg = int(base.train["segment"].max()) + 1
    logs, info = [], list(base.meta["flights"])
    t0 = time.perf_counter()
    for job in jobs:
        outcome = {"drop_s": float(o["drop_before_failure_s"])}
        w0, c0 = time.perf_counter(), time.process_time()
        log = collect.fly(job, pid_c, controller=make, outcome=outcome)
        flight = first_flight + int(job["flight"])
        log["flight"] = np.full(len(log["t"]), flight, dtype=np.int64)
        if len(log["t"]):
            log = collect.add_labels(log, pid_c, seg)
            seg = int(log["segment"][-1]) + 1
            logs.append(log)
        info.append({k: job[k] for k in ("split", "t0", "duration_s", "payload_kg", "events", "traj_kind",
                                         "traj_seed", "sim_seed")}
                    | {"flight": flight, "chunk": job["chunk"], "mode": "onpolicy", "round": len(o["predictors"]),
                       "predictor": str(path), "predictor_digest": onpolicy.predictor_digest(path),
                       "wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0,
                       "samples": len(log["t"])} | {k: outcome[k] for k in ("failed", "t_fail", "failure")})
    train = [dict(base.train), *logs]  # store.write_dataset concatenates the parts in order
    return train, dict(base.validation), {"flights": info, "seeds": base.meta.get("seeds"),
                                          "flights_wall_s": time.perf_counter() - t0,
                                          "base_cache_key": base.meta["cache_key"]}


def main(argv: list[str] | None = None) -> int:
    import argparse

    from aermani.data.generate import build_cfg

    ap = argparse.ArgumentParser(prog="python -m aermani.eval.onpolicy_flights", description=__doc__.split("\n")[0])
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of train.py's config (data.collection=onpolicy ...)")
    args = ap.parse_args(argv)
    try:
        cfg = build_cfg(args.overrides)
        c = dcfg.resolve(cfg)
        if c["collection"] != "onpolicy":
            raise ValueError(f"data.collection={c['collection']!r}: this command flies data.collection=onpolicy "
                             "(the other protocols: python -m aermani.data.generate)")
        t0 = time.perf_counter()
        ds = sim_source.load_or_generate(cfg, generator=generate, verbose=True)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    flights = [f for f in ds.meta["flights"] if f.get("mode") == "onpolicy"]
    print(f"dataset   {ds.path}")
    print(f"key       {ds.meta['cache_key']}   train {len(ds.train['t'])} samples   "
          f"time {time.perf_counter() - t0:.1f} s")
    for f in flights:
        status = f"failed at {f['t_fail']:.2f} s ({f['failure']})" if f["failed"] else "flown through"
        print(f"round {f['round']} flight {f['flight']} {1000 * f['payload_kg']:.0f} g: {f['samples']} samples, "
              f"{status}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
