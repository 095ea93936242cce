"""Bad inputs and faults, tried through the real command line as a new user would.

Every refusal: a non-zero exit (2), exactly one line on stderr naming the bad value and what is allowed, no
traceback, nothing generated or trained, and every file that existed before byte-identical afterwards. The cases
run as concurrent subprocesses from one fixture (each spends its ~2 s importing torch, so one after the other they
would take a minute). Faults that need a kill -9 are marked slow.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import ROOT, TINY_DATA, conf_yaml
from aermani.conventions import DATA_SCHEMA
from aermani.data.normalization import Normalizer
from aermani.errors import UserError
from aermani.models.base import WindowSpec, build_model
from aermani.runtime.artifact import artifact_dict, load_artifact, save_artifact
from aermani.vehicle import arm_vehicle

ARM = arm_vehicle()

PY = sys.executable


def _env(root: Path, **extra) -> dict:
    env = {**os.environ, "WANDB_MODE": "offline", "WANDB_SILENT": "true", "AERMANI_ROOT": str(root),
           "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0"}
    env.pop("AERMANI_DEBUG", None)
    return {**env, **extra}


def _tree_hashes(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _mlp_artifact(history: int = 10) -> dict:
    """The artifact dict of an untrained mlp with conf/model/mlp.yaml's config."""
    torch.manual_seed(0)
    spec = WindowSpec(history=history, horizon=8, **ARM.window_dims())
    model = build_model("mlp", spec, **conf_yaml("model/mlp.yaml")["config"]).eval()
    norm = Normalizer(np.zeros(ARM.frame_dim), np.ones(ARM.frame_dim), np.zeros(ARM.h_dim), np.ones(ARM.h_dim))
    return artifact_dict(model, norm, spec, {"schema": DATA_SCHEMA, "trained_steps": 3, "prepared": True})


class _Payload:
    """Unpickling this object calls open(marker, 'w'): the side effect a safe loader must never produce."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _flight_arrays(n: int = 600) -> dict:
    rng = np.random.default_rng(0)
    return {"t": np.arange(n) / 100.0, "chi": rng.normal(size=(n, 8)) * 0.1 + [0, 0, 1, 0, 0, 0, 0, 0],
            "chi_dot": rng.normal(size=(n, 8)) * 0.1, "tau": rng.normal(size=(n, 8)),
            "payload_mass": np.zeros(n), "attached": np.zeros(n, dtype=bool)}


def _truncated_cache(root: Path) -> Path:
    """A cached dataset at the path train.py with TINY_DATA and data.root=root looks up, with train.npz cut in half."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from aermani.data import config as dcfg
    from aermani.data.sim_source import dataset_path
    from aermani.data.store import base_meta, write_dataset

    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=[*TINY_DATA, f"data.root={root}"])
        data = OmegaConf.to_container(cfg.data, resolve=True)
    a = _flight_arrays()
    n = len(a["t"])
    arrays = a | {"H": a["tau"].copy(), "segment": np.arange(n) // 200,
                                               "flight": np.zeros(n, dtype=np.int64)}
    path = write_dataset(dataset_path(data), arrays, {k: v[:0] for k, v in arrays.items()},
                         base_meta(dcfg.resolve(data)))
    train = path / "train.npz"
    train.write_bytes(train.read_bytes()[: train.stat().st_size // 2])
    return path


def _csv(path: Path, fault: str) -> Path:
    from aermani.data.logs import write_csv

    a = _flight_arrays()
    if fault == "nan":
        a["chi"][7, 0] = np.nan  # data row 8, line 9 (line 1 is the header)
    else:
        a["t"][[20, 21]] = a["t"][[21, 20]]  # data row 22 goes back in time
    return write_csv(path, a, ARM)


def _readonly_dir(base: Path) -> Path | None:
    """A folder this process cannot create files in: chmod 555 for a normal user; root ignores permission bits, so
    there a read-only mount (/sys) stands in. None if neither exists."""
    if os.geteuid() != 0:
        d = base / "readonly"
        d.mkdir()
        d.chmod(0o555)
        return d
    try:
        (Path("/sys") / "aermani-probe").mkdir()
    except OSError:
        return Path("/sys")
    (Path("/sys") / "aermani-probe").rmdir()
    return None


def _cases(w: dict) -> dict:
    """id -> (argv after the interpreter, substrings the one stderr line must hold)."""
    tr, ev = [str(ROOT / "train.py")], [str(ROOT / "evaluate.py")]
    closed = ["model=none", "eval=closed_loop", "eval.workers=1", "logger=none"]
    cases = {
        "K=0": (tr + ["model.config.num_train_timesteps=0"], ["num_train_timesteps", "0", ">= 1"]),
        "L=-1": (tr + ["window.history=-1"], ["L=-1", ">= 1"]),
        "S=5": (tr + ["window.horizon=5"], ["S=5", "multiples of 2"]),
        "model=none": (tr + ["model=none"], ["model=none", "evaluate.py model=none", "regime_diffusion"]),
        "train payload 5000 g": (tr + ["model=mlp", "data.payloads_g=[5000]"], ["5000 g", "allowed 0..500 g"]),
        "truncated dataset": (tr + ["model=mlp", *TINY_DATA, f"data.root={w['cache_root']}"],
                              ["train.npz", "truncated", "data.regenerate=true"]),
        "NaN in a CSV log": (tr + ["model=mlp", "data=csv", f"data.path={w['nan_csv']}"],
                             ["'x'", "nan", "data row 8", "line 9"]),
        "unsorted CSV time": (tr + ["model=mlp", "data=csv", f"data.path={w['unsorted_csv']}"],
                              ["'t'", "strictly increasing", "data row 22"]),
        "resume other window": (tr + ["model=mlp", "window.history=5", f"hydra.run.dir={w['resume_run']}"],
                                ["window.history=10 in the checkpoint, 5 in this run", "resume=false"]),
        "resume other model": (tr + ["model=gp", f"hydra.run.dir={w['resume_run_2']}"],
                               ["model.name='mlp' in the checkpoint, 'gp' in this run", "hydra.run.dir"]),
        "train crafted ckpt": (tr + ["model=mlp", f"ckpt_path={w['evil']}"], ["evil.pt", "refused", "run code"]),
        "train missing ckpt": (tr + ["model=mlp", f"ckpt_path={w['base']}/none.ckpt"], ["none.ckpt", "does not exist"]),
        "eval crafted ckpt": (ev + [f"ckpt_path={w['evil']}"], ["evil.pt", "refused", "nothing was executed"]),
        "eval corrupt ckpt": (ev + [f"ckpt_path={w['corrupt']}"], ["corrupt.pt", "not a readable torch file"]),
        "eval missing ckpt": (ev + [f"ckpt_path={w['base']}/gone.pt"], ["gone.pt", "does not exist"]),
        "trials=0": (ev + closed + ["eval.trials=0"], ["trials", "got 0", ">= 1"]),
        "eval payload 5000 g": (ev + closed + ["eval.payloads_g=[5000]"], ["5000 g", "allowed 0..500 g"]),
        "export crafted ckpt": (["-m", "aermani.runtime.export", str(w["evil"]), f"{w['base']}/out.pt"],
                                ["evil.pt", "refused"]),
    }
    if w["readonly"] is not None:
        cases["read-only dataset folder"] = (tr + ["model=mlp", *TINY_DATA, f"data.root={w['readonly']}/datasets"],
                                             ["data.root=", "cannot write a dataset there", "writable data.root"])
    return cases


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> dict:
    base = tmp_path_factory.mktemp("reliability")
    w = {"base": base, "marker": base / "PAYLOAD_RAN", "cache_root": base / "cache",
         "resume_run": base / "resume_run", "resume_run_2": base / "resume_run_2", "readonly": _readonly_dir(base)}
    w["evil"] = base / "evil.pt"
    torch.save({"state_dict": {}, "x": _Payload(w["marker"])}, w["evil"])
    w["corrupt"] = base / "corrupt.pt"
    w["corrupt"].write_bytes(b"PK\x03\x04 not really a checkpoint" * 10)
    w["nan_csv"] = _csv(base / "nan.csv", "nan")
    w["unsorted_csv"] = _csv(base / "unsorted.csv", "unsorted")
    _truncated_cache(w["cache_root"])
    for run in (w["resume_run"], w["resume_run_2"]):  # one each: the cases run at once, one run per folder
        (run / "checkpoints").mkdir(parents=True)
        torch.save({"epoch": 0, "global_step": 3, "state_dict": {}, "loops": {}, "aermani": _mlp_artifact()},
                   run / "checkpoints" / "last.ckpt")
    save_artifact(base / "good" / "predictor", *_good_parts())
    before = _tree_hashes(base)

    def run(item):
        name, (argv, _) = item
        slug = "".join(ch if ch.isalnum() else "_" for ch in name)
        extra = [] if "hydra.run.dir" in " ".join(argv) or "-m" in argv[:1] else [f"hydra.run.dir={base}/runs/{slug}"]
        if not any(a.startswith("data.root=") for a in argv) and "-m" not in argv[:1]:
            extra.append(f"data.root={base}/fresh/{slug}")
        t0 = time.perf_counter()
        proc = subprocess.run([PY, *argv, *extra], cwd=base, env=_env(base), capture_output=True, text=True,
                              timeout=300)
        return name, (proc, time.perf_counter() - t0)

    cases = _cases(w)
    with ThreadPoolExecutor(max_workers=6) as pool:
        w["results"] = dict(pool.map(run, cases.items()))
    w["cases"], w["before"], w["after"] = cases, before, _tree_hashes(base)
    yield w
    if w["readonly"] is not None and os.geteuid() != 0:
        w["readonly"].chmod(0o755)


def _good_parts():
    art = _mlp_artifact()
    spec = WindowSpec(**art["spec"])
    model = build_model("mlp", spec, **art["model_config"])
    return model, Normalizer.from_dict(art["normalizer"]), spec, art["meta"]


CASE_IDS = ["K=0", "L=-1", "S=5", "model=none", "train payload 5000 g", "truncated dataset", "NaN in a CSV log",
            "unsorted CSV time", "resume other window", "resume other model", "train crafted ckpt",
            "train missing ckpt", "eval crafted ckpt", "eval corrupt ckpt", "eval missing ckpt", "trials=0",
            "eval payload 5000 g", "export crafted ckpt", "read-only dataset folder"]


@pytest.mark.parametrize("case", CASE_IDS)
def test_refusal_is_one_line_before_any_work(world, case):
    if case not in world["cases"]:
        pytest.skip("no read-only folder on this machine (root, and /sys is writable)")
    proc, _ = world["results"][case]
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-3000:])
    assert len(lines) == 1, proc.stderr
    assert "error: " in lines[0], lines
    for part in world["cases"][case][1]:
        assert part in lines[0], (part, lines[0])
    assert "Traceback" not in proc.stdout + proc.stderr
    slug = "".join(ch if ch.isalnum() else "_" for ch in case)
    assert not (world["base"] / "fresh" / slug).exists(), "a dataset folder was created"
    run = world["base"] / "runs" / slug
    assert not any((run / f).exists() for f in ("checkpoints", "metrics.json", "predictor", "csv"))


def test_no_file_changed_and_no_payload_ran(world):
    assert not world["marker"].exists(), "loading a crafted checkpoint ran its payload"
    changed = {k for k, h in world["before"].items() if world["after"].get(k) != h}
    assert not changed, changed
    new_in_datasets = [k for k in world["after"] if k not in world["before"] and k.startswith(("cache", "fresh"))]
    assert not new_in_datasets, new_in_datasets


def test_debug_flag_gives_the_traceback(tmp_path):
    proc = subprocess.run([PY, str(ROOT / "train.py"), "window.history=-1", f"hydra.run.dir={tmp_path}/run",
                           f"data.root={tmp_path}/ds"], cwd=tmp_path, env=_env(tmp_path, AERMANI_DEBUG="1"),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    assert "Traceback" in proc.stderr and "UserError: history L must be >= 1, got L=-1" in proc.stderr


# ------------------------------------------------------------------------------------------------- in process --
@pytest.mark.parametrize("how", ["torch.save", "pickle"])
def test_crafted_checkpoint_is_refused_without_running(tmp_path, how):
    import pickle

    marker, path = tmp_path / "ran", tmp_path / "crafted.pt"
    if how == "pickle":
        path.write_bytes(pickle.dumps({"aermani": _Payload(marker)}))
    else:
        torch.save({"aermani": _Payload(marker)}, path)
    with pytest.raises(UserError, match="crafted.pt refused: loading it would run code"):
        load_artifact(path)
    assert not marker.exists()


def _full_disk(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_full_disk_names_the_folder_and_keeps_the_previous_artifact(tmp_path, monkeypatch):
    from aermani.runtime import pretrained

    path = save_artifact(tmp_path / "predictor", *_good_parts())
    good = _tree_hashes(path)
    monkeypatch.setattr(pretrained, "save_file", _full_disk)
    with pytest.raises(UserError, match=r"predictor: disk full .*previous folder is unchanged"):
        save_artifact(path, *_good_parts())
    assert _tree_hashes(path) == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["predictor"]  # no temporary folder left


def test_full_disk_keeps_the_previous_dataset(tmp_path, monkeypatch):
    from aermani.data import store

    a = _flight_arrays(50)
    arrays = a | {"H": a["tau"], "segment": np.zeros(50, dtype=np.int64), "flight": np.zeros(50, dtype=np.int64)}
    empty = {k: v[:0] for k, v in arrays.items()}
    path = store.write_dataset(tmp_path / "key", arrays, empty, {"schema": DATA_SCHEMA})
    before = _tree_hashes(path)
    monkeypatch.setattr(store, "_write_concatenated", _full_disk)  # every field's bytes go through it
    with pytest.raises(UserError, match=r"key/train.npz: disk full .*dataset at .*key is unchanged"):
        store.write_dataset(path, arrays, empty, {"schema": DATA_SCHEMA}, overwrite=True)
    assert _tree_hashes(path) == before
    assert [p.name for p in tmp_path.iterdir()] == ["key"]


def test_outputs_are_written_0644(tmp_path):
    from aermani.eval.metrics import write_metrics_json

    old = os.umask(0o022)
    try:
        art = save_artifact(tmp_path / "predictor", *_good_parts())
        metrics = write_metrics_json(tmp_path / "metrics.json", {"a": 1.0})
    finally:
        os.umask(old)
    files = [art / "config.json", art / "model.safetensors", metrics]
    assert [oct(p.stat().st_mode & 0o777) for p in files] == ["0o644"] * 3
    assert oct(art.stat().st_mode & 0o777) == "0o755"  # the folder as mkdir makes one
    assert json.loads(metrics.read_text()) == {"a": 1.0}


def test_pool_workers_exit_when_their_parent_is_killed(tmp_path):
    """A parent that only starts a spawn pool of sleeping workers, killed with -9: its workers go within seconds."""
    script = ("import multiprocessing as mp, os, sys, time\n"
              "from aermani.worker_watchdog import exit_with_parent\n"
              "if __name__ == '__main__':\n"
              "    pool = mp.get_context('spawn').Pool(2, initializer=exit_with_parent, initargs=(os.getpid(), 0.1))\n"
              "    pool.map_async(time.sleep, [60, 60])\n"
              "    print(' '.join(str(p.pid) for p in pool._pool), flush=True)\n"
              "    time.sleep(60)\n")
    proc = subprocess.Popen([PY, "-c", script], stdout=subprocess.PIPE, text=True, env=_env(tmp_path))
    workers = [int(p) for p in proc.stdout.readline().split()]
    assert len(workers) == 2 and all(_alive(p) for p in workers)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.1)
    assert not any(_alive(p) for p in workers)


def _alive(pid: int) -> bool:
    """Running (a zombie awaiting its reaper counts as gone)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, IndexError):
        return False


# ------------------------------------------------------------------------------------------------- kill -9 --
def _children(pid: int) -> list[int]:
    """Pool workers of `pid` (multiprocessing's resource tracker excluded)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmd = (stat.parent / "cmdline").read_bytes().decode(errors="replace")
        except (FileNotFoundError, ProcessLookupError, IndexError):
            continue
        if int(fields[1]) == pid and "resource_tracker" not in cmd:
            out.append(int(stat.parent.name))
    return out


def _wait_for(predicate, timeout_s: float, what: str):
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


@pytest.mark.slow
def test_kill_9_of_generation_ends_its_workers(tmp_path):
    argv = [PY, "-m", "aermani.data.generate", "data.flight_s=300", "data.payloads_g=[0,200]", "data.processes=2",
            "--root", str(tmp_path / "datasets")]
    proc = subprocess.Popen(argv, cwd=tmp_path, env=_env(tmp_path), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    workers = _wait_for(lambda: (lambda c: c if len(c) == 2 else None)(_children(proc.pid)), 120, "two workers")
    time.sleep(2.0)  # flying by now
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    t0 = time.time()
    _wait_for(lambda: not any(_alive(p) for p in workers), 15, "the workers to exit")
    assert time.time() - t0 < 15
    assert not list((tmp_path / "datasets").glob("[0-9a-f]*"))  # no dataset, not even a partial one


def _train(run: Path, root: Path, steps: int) -> list[str]:
    return [PY, str(ROOT / "train.py"), "model=mlp", "logger=csv", *TINY_DATA, f"data.root={root}/datasets",
            f"hydra.run.dir={run}", f"trainer.max_steps={steps}", "trainer.val_check_interval=10",
            "trainer.limit_val_batches=2", "callbacks.progress_bar=null"]


@pytest.mark.slow
def test_resume_after_kill_9_ends_within_the_documented_bound(tmp_path):
    steps = 60
    straight = tmp_path / "straight"
    subprocess.run(_train(straight, tmp_path, steps), cwd=tmp_path, env=_env(tmp_path), check=True,
                   capture_output=True, timeout=900)
    run = tmp_path / "killed"
    proc = subprocess.Popen(_train(run, tmp_path, steps), cwd=tmp_path, env=_env(tmp_path),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def checkpointed() -> bool:
        try:
            return torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)["global_step"] >= 30
        except Exception:  # not there yet, or being written (the rename is atomic, the read may race it)
            return False

    _wait_for(checkpointed, 600, "last.ckpt at step 30")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (run / "metrics.json").exists()
    second = subprocess.run(_train(run, tmp_path, steps), cwd=tmp_path, env=_env(tmp_path), capture_output=True,
                            text=True, timeout=900)
    assert second.returncode == 0, second.stderr[-3000:]
    assert "resuming from" in second.stdout + second.stderr
    a, b = (json.loads((r / "metrics.json").read_text()) for r in (straight, run))
    assert a["train/steps"] == b["train/steps"] == steps
    print(f"resume after kill -9: val/rmse_norm {a['val/rmse_norm']!r} vs {b['val/rmse_norm']!r}")
    val = sorted(k for k in a if k.startswith("val/"))
    assert val and [a[k] for k in val] == [b[k] for k in val]  # the same floats, not merely close


@pytest.mark.parametrize("args, named", [(["no-such-commit"], "COMMIT=no-such-commit"),
                                         (["HEAD", "0"], "PAIRS=0"), (["HEAD", "1", "two"], "THREADS=two")])
def test_bench_train_against_refuses_a_bad_argument_before_any_work(args, named):
    proc = subprocess.run(["bash", str(ROOT / "experiments" / "bench_train_against.sh"), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith("error: ") and named in proc.stderr and len(proc.stderr.splitlines()) == 1


@pytest.mark.parametrize("args, named", [(["no-such-commit"], "COMMIT=no-such-commit"), (["HEAD", "0"], "STEPS=0")])
def test_same_numbers_against_refuses_a_bad_argument_before_any_work(args, named):
    proc = subprocess.run(["bash", str(ROOT / "experiments" / "same_numbers_against.sh"), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith("error: ") and named in proc.stderr and len(proc.stderr.splitlines()) == 1
