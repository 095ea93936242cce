"""Training flights that excite the vehicle rather than one controller (``data.collection=excite``).

Under the paper's protocol (``collection: pid``) every training flight is flown by one PID cascade, so a model can
predict the next command from the last one and the PID law instead of learning the vehicle. ``excite`` flies each
payload condition's ``flight_s`` as ``len(excite.modes)`` sub-flights of equal length (times ``chunks_per_flight``),
each restarting from hover, one mode each, so both protocols hold the same minutes and samples:

  pid_gains*   the data-collection PID with every gain vector scaled by its own log-uniform factor in
               ``excite.gain_range`` (drawn per sub-flight)
  asmc*        the closed loop's ASMC with no learned residual (H_hat = the nominal prior or 0: ``excite.asmc_prior``)
  *_chirp      plus a logarithmic chirp on every axis of the command, ``excite.freq_hz`` swept over the sub-flight
  *_multisine  plus a multisine on every axis (``excite.multisine_terms`` log-uniform frequencies in freq_hz, random
               phases), scaled so its peak is exactly the axis's amplitude

The excitation is added on top of the tracking command (the logged tau includes it), per axis at most
``excite.amplitude`` (N for x, y, z; N m for roll, pitch, yaw and the joints), tapered in over ``TAPER_S``. The
validation flight and the benchmark flights (data/benchmark_flights.py) are never changed by the option. Every draw
comes from SeedSequence([seed, flight, chunk, 1]), so a dataset is reproduced by its seed.
"""

from __future__ import annotations

import inspect

import numpy as np

from aermani.data import onpolicy

COLLECTIONS = ("pid", "excite", "onpolicy")  # onpolicy: data/onpolicy.py
# mode -> (controller, randomized PID gains, excitation)
MODES = {
    "pid": ("pid", False, None),
    "pid_chirp": ("pid", False, "chirp"),
    "pid_multisine": ("pid", False, "multisine"),
    "pid_gains": ("pid", True, None),
    "pid_gains_chirp": ("pid", True, "chirp"),
    "pid_gains_multisine": ("pid", True, "multisine"),
    "asmc": ("asmc", False, None),
    "asmc_chirp": ("asmc", False, "chirp"),
    "asmc_multisine": ("asmc", False, "multisine"),
}
PRIORS = ("nominal", "zero")
# The PIDCascade gain vectors a pid_gains mode scales, each by its own factor.
GAINS = ("kp_pos", "kd_pos", "ki_pos", "kp_att", "kd_att", "ki_att", "kp_joint", "kd_joint", "ki_joint")
TAPER_S = 2.0  # the excitation rises smoothly from 0 over the first seconds of a sub-flight (the hover start)


def check(c: dict) -> None:
    """Refuse a bad collection, excite or onpolicy section in one line naming the value and what is allowed."""
    if c["collection"] not in COLLECTIONS:
        raise ValueError(f"data.collection={c['collection']!r}; allowed: {', '.join(COLLECTIONS)}")
    if c["collection"] == "pid":
        return
    if c["source"] != "sim":
        raise ValueError(f"data.collection={c['collection']!r} flies simulated flights; data source "
                         f"{c['source']!r} allows collection 'pid' only (its logs are what they are)")
    if c["collection"] == "onpolicy":
        onpolicy.check(c)
        return
    e = c["excite"]
    bad = [m for m in e["modes"] if m not in MODES]
    if bad or not e["modes"]:
        raise ValueError(f"data.excite.modes={list(e['modes'])}: a non-empty list of {', '.join(MODES)}")
    amp = np.asarray(e["amplitude"], dtype=float)
    if amp.shape != (8,) or not np.all(np.isfinite(amp)) or np.any(amp < 0):
        raise ValueError(f"data.excite.amplitude={list(e['amplitude'])}: 8 numbers >= 0 "
                         "[x, y, z N; roll, pitch, yaw, a1, a2 N m]")
    lo, hi = (float(x) for x in e["freq_hz"])
    nyquist = float(c["control_hz"]) / 2
    if not 0 < lo <= hi < nyquist:
        raise ValueError(f"data.excite.freq_hz={list(e['freq_hz'])}: 0 < low <= high < control_hz/2 = "
                         f"{nyquist:g} Hz")
    glo, ghi = (float(x) for x in e["gain_range"])
    if not 0 < glo <= ghi:
        raise ValueError(f"data.excite.gain_range={list(e['gain_range'])}: 0 < low <= high")
    if int(e["multisine_terms"]) < 1:
        raise ValueError(f"data.excite.multisine_terms={e['multisine_terms']}: must be >= 1")
    if e["asmc_prior"] not in PRIORS:
        raise ValueError(f"data.excite.asmc_prior={e['asmc_prior']!r}; allowed: {', '.join(PRIORS)}")


def sub_flights(c: dict) -> int:
    """Sub-flights per payload condition: one per mode (times chunks_per_flight) under excite, else
    chunks_per_flight."""
    k = int(c["chunks_per_flight"])
    return k * len(c["excite"]["modes"]) if c["collection"] == "excite" else k


def mode_job(c: dict, flight: int, chunk: int) -> dict:
    """The job fields of sub-flight ``chunk`` of ``flight`` under excite (collect.fly reads them): its mode, its
    controller, and the drawn PID gain factors and excitation seed where the mode has them."""
    e = c["excite"]
    name = e["modes"][chunk % len(e["modes"])]
    controller, gains, kind = MODES[name]
    rng = np.random.default_rng(np.random.SeedSequence([int(c["seed"]), flight, chunk, 1]))
    out = {"mode": name, "controller": controller}
    if controller == "asmc":
        out.update(asmc={}, prior=e["asmc_prior"])
    if gains:
        lo, hi = np.log(np.asarray(e["gain_range"], dtype=float))
        out["pid_scale"] = {g: float(np.exp(rng.uniform(lo, hi))) for g in GAINS}
    if kind is not None:
        out["excitation"] = {"kind": kind, "seed": int(rng.integers(2**31))}
    return out


def pid_kwargs(pid_cfg: dict, scale: dict | None) -> dict:
    """PIDCascade kwargs: the data config's ``pid`` over the cascade's defaults, each gain vector times its factor."""
    if not scale:
        return dict(pid_cfg)
    from aermani.control.pid import PIDCascade

    defaults = {k: p.default for k, p in inspect.signature(PIDCascade).parameters.items()}
    out = {**defaults, **pid_cfg}
    for g, f in scale.items():
        out[g] = (np.asarray(out[g], dtype=float) * float(f)).tolist()
    return out


def signal(job: dict, c: dict, n_ctrl: int) -> np.ndarray | None:
    """(n_ctrl, 8) excitation at the control steps of the sub-flight, or None for a mode without one."""
    ex = job.get("excitation")
    if ex is None:
        return None
    e = c["excite"]
    rng = np.random.default_rng(ex["seed"])
    t = np.arange(n_ctrl) / float(c["control_hz"])
    lo, hi = (float(x) for x in e["freq_hz"])
    amp = np.asarray(e["amplitude"], dtype=float)
    out = np.zeros((n_ctrl, len(amp)))
    duration = max(float(job["duration_s"]), 1e-9)
    for axis in range(len(amp)):
        phase0 = rng.uniform(0, 2 * np.pi)
        if ex["kind"] == "chirp":
            # logarithmic sweep lo -> hi (or hi -> lo, drawn per axis so the axes are not in step)
            f0, f1 = (lo, hi) if rng.random() < 0.5 else (hi, lo)
            if f0 == f1:
                phase = 2 * np.pi * f0 * t
            else:
                k = np.log(f1 / f0) / duration
                phase = 2 * np.pi * f0 * np.expm1(k * t) / k
            wave = np.sin(phase + phase0)
        else:
            n = int(e["multisine_terms"])
            freqs = np.exp(rng.uniform(np.log(lo), np.log(hi), n))
            phases = rng.uniform(0, 2 * np.pi, n)
            wave = np.sin(2 * np.pi * freqs[None] * t[:, None] + phases[None]).sum(1)
            peak = np.abs(wave).max()
            wave = wave / peak if peak > 0 else wave
        out[:, axis] = amp[axis] * wave
    taper = 0.5 - 0.5 * np.cos(np.pi * np.clip(t / TAPER_S, 0.0, 1.0))
    return out * taper[:, None]
