"""data.collection (data/excitation.py): the paper's PID protocol unchanged, the excite protocol reproducible, as long
as the PID's, visibly not the PID law, and scored on the same benchmark flights."""

from __future__ import annotations

import json

import numpy as np
import pytest

from aermani.data import benchmark_flights, excitation, sim_source
from aermani.data import config as dcfg
from experiments.pid_law_share import pid_law_residual

PAPER_KEY, BENCHMARK_KEY = "edd422d0b4e89f52", "9408a4d6f34304bc"  # experiments/results/benchmark.md


def _key(c: dict) -> str:
    return dcfg.cache_key(sim_source.with_sim_params(dcfg.resolve(c)))


def _small(tmp_path, name: str, **kw) -> dict:
    """Two payload conditions of 10 s: five 2 s sub-flights each under excite's default modes."""
    c = {"root": str(tmp_path / name), "flight_s": 10.0, "payloads_g": [0, 200], "segment_s": 2.0,
         "validation": {"payload_g": 100, "duration_s": 4.0}, "processes": 1}
    return {**c, **kw}


def test_the_paper_protocol_keeps_its_cache_keys():
    """collection=pid (the default) keys the published datasets whatever the excite section says; excite and its
    settings enter the key; the benchmark flights have one key under both."""
    assert _key({}) == _key({"collection": "pid", "excite": {"freq_hz": [1, 2]}}) == PAPER_KEY
    excite = _key({"collection": "excite"})
    assert excite != PAPER_KEY and excite != _key({"collection": "excite", "excite": {"amplitude": [0.0] * 8}})
    for c in ({}, {"collection": "excite"}, {"collection": "excite", "excite": {"modes": ["asmc"]}}):
        assert dcfg.cache_key(sim_source.with_sim_params(benchmark_flights.resolve(c))) == BENCHMARK_KEY


def test_the_benchmark_flights_do_not_depend_on_the_protocol():
    """Tables I and II score every model on the same flights: the benchmark jobs and the config that flies them are
    the pid protocol's under excite."""
    pid, exc = benchmark_flights.resolve({}), benchmark_flights.resolve({"collection": "excite"})
    assert benchmark_flights.jobs(exc) == benchmark_flights.jobs(pid)
    assert dcfg.generating_part(exc) == dcfg.generating_part(pid)


@pytest.mark.parametrize("kw, message", [
    ({"collection": "dagger"}, "data.collection='dagger'; allowed: pid, excite"),
    ({"collection": "excite", "excite": {"modes": ["asmc", "lqr"]}},
     r"data.excite.modes=\['asmc', 'lqr'\]: a non-empty list of pid, "),
    ({"collection": "excite", "excite": {"modes": []}}, r"data.excite.modes=\[\]: a non-empty list of pid,"),
    ({"collection": "excite", "excite": {"amplitude": [0.1] * 7}}, "data.excite.amplitude=.*8 numbers >= 0"),
    ({"collection": "excite", "excite": {"amplitude": [-0.1] * 8}}, "data.excite.amplitude=.*8 numbers >= 0"),
    ({"collection": "excite", "excite": {"freq_hz": [1, 60]}}, r"freq_hz=\[1, 60\]: .*control_hz/2 = 50 Hz"),
    ({"collection": "excite", "excite": {"gain_range": [0, 2]}}, r"gain_range=\[0, 2\]: 0 < low <= high"),
    ({"collection": "excite", "excite": {"multisine_terms": 0}}, "multisine_terms=0: must be >= 1"),
    ({"collection": "excite", "excite": {"asmc_prior": "gp"}}, "asmc_prior='gp'; allowed: nominal, zero"),
    ({"collection": "excite", "source": "csv", "path": "x.csv"}, "data source 'csv' allows collection 'pid' only"),
])
def test_bad_values_are_refused_in_one_line(kw, message):
    with pytest.raises(ValueError, match=message) as e:
        dcfg.resolve(kw)
    assert "\n" not in str(e.value)


def test_the_cli_refuses_a_bad_collection_before_any_flight(tmp_path, capsys):
    from aermani.data import generate

    assert generate.main(["data.collection=random", "--root", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: data.collection='random'; allowed: pid, excite, onpolicy" and not list(tmp_path.iterdir())


def test_signals_stay_within_their_amplitudes():
    c = dcfg.resolve({"collection": "excite"})
    amp = np.asarray(c["excite"]["amplitude"])
    for kind in ("chirp", "multisine"):
        push = excitation.signal({"excitation": {"kind": kind, "seed": 3}, "duration_s": 60.0}, c, 6000)
        assert push.shape == (6000, 8) and np.all(np.abs(push) <= amp + 1e-12)
        assert np.all(np.abs(push[:10]) < 0.01 * amp + 1e-12)  # tapered in from hover
        if kind == "multisine":
            assert np.allclose(np.abs(push[200:]).max(0), amp, rtol=0.05)
    assert excitation.signal({"duration_s": 60.0}, c, 6000) is None


def test_pid_gain_factors_scale_every_gain_within_the_range():
    c = dcfg.resolve({"collection": "excite"})
    job = excitation.mode_job(c, flight=1, chunk=0)  # pid_gains
    assert job["mode"] == "pid_gains" and set(job["pid_scale"]) == set(excitation.GAINS)
    assert all(0.7 <= f <= 1.4 for f in job["pid_scale"].values())
    kw = excitation.pid_kwargs({}, job["pid_scale"])
    assert kw["kp_pos"] == pytest.approx([4.0 * job["pid_scale"]["kp_pos"]] * 2 + [8.0 * job["pid_scale"]["kp_pos"]])
    assert excitation.pid_kwargs({"mass": 2.0}, None) == {"mass": 2.0}
    assert excitation.mode_job(c, 1, 0) == job and excitation.mode_job(c, 1, 5) != job  # seeded by (seed, f, chunk)


def test_excite_is_reproducible_as_long_as_pid_and_not_the_pid_law(tmp_path):
    """The excite dataset: byte-identical for one seed (whatever the process count), another for another seed, the
    same samples, segments and validation flight as the pid protocol, and its commands measurably not the nominal
    PID law (which the pid protocol's commands are, exactly)."""
    pytest.importorskip("aermani.sim.vehicle")
    pid = sim_source.load_or_generate(_small(tmp_path, "pid"))
    a = sim_source.load_or_generate(_small(tmp_path, "a", collection="excite"))
    b = sim_source.load_or_generate(_small(tmp_path, "b", collection="excite", processes=2))
    other = sim_source.load_or_generate(_small(tmp_path, "c", collection="excite", seed=1))
    assert (a.path / "train.npz").read_bytes() == (b.path / "train.npz").read_bytes()
    assert not np.array_equal(a.train["tau"], other.train["tau"])
    assert len(a.train["t"]) == len(pid.train["t"]) == 2000
    assert len(set(a.train["segment"].tolist())) == len(set(pid.train["segment"].tolist()))
    for k in pid.validation:
        assert np.array_equal(a.validation[k], pid.validation[k]), k
    flights = [f for f in json.loads((a.path / "meta.json").read_text())["flights"] if f["split"] == "train"]
    assert [f["mode"] for f in flights] == list(dcfg.resolve({})["excite"]["modes"]) * 2
    pid_flights = [f for f in json.loads((pid.path / "meta.json").read_text())["flights"] if f["split"] == "train"]
    assert np.abs(pid_law_residual(pid.train, pid_flights)).max() < 1e-9
    off_law = np.sqrt((pid_law_residual(a.train, flights) ** 2).mean(0))
    assert np.all(off_law > 0.01), off_law  # every axis, the joints included


def test_excitation_is_what_the_command_carries_beyond_the_pid(tmp_path):
    """A nominal-PID sub-flight with a multisine logs exactly the PID law plus the signal (the logged tau is what
    flew); one with the paper's PID alone is the paper's flight."""
    pytest.importorskip("aermani.sim.vehicle")
    base = dict(payloads_g=[200], flight_s=6.0)
    pid = sim_source.load_or_generate(_small(tmp_path, "pid", **base))
    same = sim_source.load_or_generate(_small(tmp_path, "same", collection="excite", excite={"modes": ["pid"]},
                                              **base))
    for k in pid.train:
        assert np.array_equal(same.train[k], pid.train[k]), k
    ms = sim_source.load_or_generate(_small(tmp_path, "ms", collection="excite", excite={"modes": ["pid_multisine"]},
                                            **base))
    c = sim_source.with_sim_params(dcfg.resolve(_small(tmp_path, "ms", collection="excite",
                                                       excite={"modes": ["pid_multisine"]}, **base)))
    from aermani.data.collect import _jobs

    job = _jobs(c)[0]
    push = excitation.signal(job, c, 600)
    flights = [f for f in json.loads((ms.path / "meta.json").read_text())["flights"] if f["split"] == "train"]
    assert np.allclose(pid_law_residual(ms.train, flights), push, atol=1e-9)


def test_common_scale_rescores_physical_rmse_on_the_reference_std():
    """experiments/common_scale.py: with a run's own std it gives the run's own rmse_norm; with another it divides
    the same physical RMSE by that std; --step picks the diffusion step's rows where a run has them."""
    from experiments.common_scale import COLUMNS, rescored

    own, ref = np.arange(1.0, 9.0), np.full(8, 2.0)
    rmse = np.linspace(0.1, 0.8, 8)
    metrics = {}
    for k, prefix in enumerate(COLUMNS.values()):
        for i in range(8):
            metrics[f"{prefix}/rmse/H{i + 1}"] = (k + 1) * rmse[i]
            metrics[f"{prefix}_step1/rmse/H{i + 1}"] = 10 * (k + 1) * rmse[i]
    assert rescored(metrics, own)["mean"] == pytest.approx(np.mean(rmse / own))
    assert rescored(metrics, ref)["ctrl shift"] == pytest.approx(4 * np.mean(rmse) / 2)
    assert rescored(metrics, ref, step=1)["events"] == pytest.approx(20 * np.mean(rmse) / 2)
