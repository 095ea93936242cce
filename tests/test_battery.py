"""The fault battery: what a new user, a damaged file or a full disk does to the commands, each case reproduced as
the user met it (through the real command line where that is how it happened).

Refusals: exit status 2, exactly one stderr line ``error: ...`` naming the bad value (or file and field) and what is
allowed, no traceback, before any work (nothing generated, no file of an earlier run changed). Faults: a full disk
is a real small tmpfs where this process may mount one (root), else an injected ENOSPC; the lock cases start real
processes. docs/failure_modes.md states what these guarantee.
"""

from __future__ import annotations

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

from conftest import ROOT, TINY_DATA
from test_reliability import _env, _flight_arrays, _tree_hashes, _wait_for

PY = sys.executable
TRAIN, EVAL = str(ROOT / "train.py"), str(ROOT / "evaluate.py")
QUICK_TRAIN = ["model=mlp", "logger=csv", *TINY_DATA, "trainer.val_check_interval=3", "trainer.limit_val_batches=1",
               "callbacks.progress_bar=null"]
QUICK_OPEN_LOOP = ["eval=open_loop", "eval.benchmark=false", "eval.plots=false", "logger=none", *TINY_DATA]


# ------------------------------------------------------------------------------------------------ helpers --
def _mount_tmpfs(path: Path, options: str) -> bool:
    """A real small (or read-only) file system at `path`; False where this process may not mount one."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        return False
    return subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                          capture_output=True).returncode == 0


def _umount(path: Path) -> None:
    subprocess.run(["umount", "-l", str(path)], capture_output=True)


def _write_csv(path: Path, change=None, rows: int = 600) -> Path:
    from aermani.data.logs import write_csv
    from aermani.vehicle import arm_vehicle

    a = _flight_arrays(rows)
    if change:
        change(a)
    return write_csv(path, a, arm_vehicle())


def _edited(src: Path, dst: Path, edit) -> Path:
    """A copy of the artifact folder `src` with `edit(d)` applied to its dict (as a user or a bad tool would), as a
    folder (config.json allowing NaN, as Python's json does) or, for a `dst` named .pt, the torch file training
    wrote before the folder."""
    from safetensors.torch import save_file

    from aermani.runtime.pretrained import CONFIG_KEYS, read_pretrained

    d = read_pretrained(src)
    edit(d)
    if dst.suffix == ".pt":
        torch.save(d, dst)
        return dst
    dst.mkdir()
    (dst / "config.json").write_text(json.dumps({k: d[k] for k in CONFIG_KEYS if k in d}))
    save_file(d["state_dict"], str(dst / "model.safetensors"))
    return dst


def _first_float_weight(d: dict) -> str:
    return next(k for k, v in d["state_dict"].items() if v.is_floating_point() and v.numel() > 1)


def _set_nan_weight(d: dict) -> None:
    d["state_dict"][_first_float_weight(d)].view(-1)[0] = float("nan")


def _reshape_weight_without_digest(d: dict) -> None:
    d.pop("digest", None)  # a file as written before artifacts carried a digest
    k = _first_float_weight(d)
    d["state_dict"][k] = torch.zeros(3, 3)


def _trained_run(base: Path) -> Path:
    """A finished tiny mlp run on simulated data (6 steps), its dataset cached under base/cache."""
    run = base / "trained"
    subprocess.run([PY, TRAIN, *QUICK_TRAIN, f"hydra.run.dir={run}", f"data.root={base}/cache",
                    "trainer.max_steps=6"], cwd=base, env=_env(base), check=True, capture_output=True, timeout=600)
    return run


def _readonly_folder(base: Path) -> Path:
    d = base / "readonly"
    if not _mount_tmpfs(d, "ro,size=64k"):
        d.chmod(0o555)  # a normal user: permission bits stop the mkdir (root ignores them, hence the mount)
    return d


# ------------------------------------------------------------------------------------------ the refusals --
def _cases(w: dict) -> dict:
    """id -> (argv after the interpreter, substrings the one stderr line must hold)."""
    from aermani.data.config import SOURCES

    run, ckpt, cache = w["run"], w["run"] / "predictor", f"data.root={w['base']}/cache"
    ev = [EVAL, *QUICK_OPEN_LOOP, cache]
    tr = [TRAIN, *QUICK_TRAIN, "trainer.max_steps=3"]  # short where an unfixed check lets it train
    return {
        "resume on other data": (
            [TRAIN, *QUICK_TRAIN, f"hydra.run.dir={run}", "data=csv", f"data.path={w['good_csv']}",
             "trainer.max_steps=12"],
            ["cannot resume from", "last.ckpt", "data content key", "resume=false"]),
        "1e30 in a CSV flight": (tr + ["data=csv", f"data.path={w['huge_csv']}"],
                                 ["huge.csv", "'tau_z'", "1e+30", "data row 51", "line 52", "<= 719.4"]),
        "NaN weights": (ev + [f"ckpt_path={w['nan_weights']}"], ["nan_weights", "weight", "nan", "finite"]),
        "NaN normalizer": (ev + [f"ckpt_path={w['nan_norm']}"], ["nan_norm", "normalizer frame_std[3]", "nan",
                                                                 "finite number > 0"]),
        "window metadata L=5 on L=10 weights": (ev + [f"ckpt_path={w['short_window']}"],
                                                ["short_window", "changed after it was written", "L=5"]),
        "model name changed": (ev + [f"ckpt_path={w['renamed']}"], ["renamed", "changed", "'gp'"]),
        "weight shape changed": (ev + [f"ckpt_path={w['reshaped']}"],
                                 ["reshaped.pt", "weights do not fit model 'mlp'", "size mismatch"]),
        "lr=-0.001": (tr + ["model.optimizer.lr=-0.001"], ["model.optimizer.lr=-0.001", ">= 0"]),
        "scheduler typo": (tr + ["model.scheduler={_target_:torch.optim.lr_scheduler.ExponentialLR,_partial_:true,"
                                 "gammma:0.9}"], ["model.scheduler", "ExponentialLR", "gammma"]),
        "one-row CSV": (tr + ["data=csv", f"data.path={w['one_row_csv']}"],
                        ["no training windows", "1 samples", "L+S+1=19"]),
        "point_samples=0": (ev + [f"ckpt_path={ckpt}", "eval.point_samples=0"],
                            ["eval.point_samples", ">= 1", "got 0"]),
        "backend=nonsense": (ev + [f"ckpt_path={ckpt}", "predictor.backend=nonsense"],
                             ["predictor.backend='nonsense'", "'auto'", "native"]),
        "read-only hydra.run.dir": (tr + [f"hydra.run.dir={w['readonly']}/run"],
                                    ["cannot create", str(w["readonly"]), "hydra.run.dir"]),
        "binary file named .csv": (tr + ["data=csv", f"data.path={w['binary_csv']}"],
                                   ["binary.csv", "not a text file", "header row"]),
        "log of another schema": (tr + ["data=csv", f"data.path={w['other_schema']}"],
                                  ["mocap.csv", "another schema", f"data sources are {', '.join(SOURCES)}"]),
        "unknown group option": ([TRAIN, "model=transformerx"],
                                 ["model=transformerx", "no such option", "regime_diffusion, sysid"]),
        "typo'd key": ([TRAIN, "window.histroy=3"], ["window.histroy", "no such key", "history, horizon"]),
        "eval unknown option": ([EVAL, "eval=closedloop"], ["eval=closedloop", "closed_loop, open_loop"]),
    }


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> dict:
    base = tmp_path_factory.mktemp("battery")
    w = {"base": base, "run": _trained_run(base), "readonly": _readonly_folder(base)}
    ckpt = w["run"] / "predictor"
    w["good_csv"] = _write_csv(base / "good.csv")
    w["huge_csv"] = _write_csv(base / "huge.csv", lambda a: a["tau"].__setitem__((50, 2), 1e30))
    w["one_row_csv"] = _write_csv(base / "one_row.csv", rows=1)
    w["binary_csv"] = base / "binary.csv"
    w["binary_csv"].write_bytes(bytes(range(256)) * 64)
    w["other_schema"] = base / "mocap.csv"  # a motion-capture export: time, position, quaternion
    w["other_schema"].write_text("timestamp,px,py,pz,qw,qx,qy,qz\n" +
                                 "".join(f"{i / 100},0,0,1,1,0,0,0\n" for i in range(300)))
    w["nan_weights"] = _edited(ckpt, base / "nan_weights", _set_nan_weight)
    w["nan_norm"] = _edited(ckpt, base / "nan_norm", lambda d: d["normalizer"]["frame_std"].__setitem__(3, np.nan))
    w["short_window"] = _edited(ckpt, base / "short_window", lambda d: d["spec"].__setitem__("history", 5))
    w["renamed"] = _edited(ckpt, base / "renamed", lambda d: d.__setitem__("model_name", "gp"))
    w["reshaped"] = _edited(ckpt, base / "reshaped.pt", _reshape_weight_without_digest)
    before = _tree_hashes(w["run"])

    def run(item):
        name, (argv, _) = item
        slug = "".join(ch if ch.isalnum() else "_" for ch in name)
        extra = [] if any(a.startswith("hydra.run.dir=") for a in argv) else [f"hydra.run.dir={base}/runs/{slug}"]
        if not any(a.startswith("data.root=") for a in argv):
            extra.append(f"data.root={base}/fresh/{slug}")
        t0 = time.perf_counter()
        proc = subprocess.run([PY, *argv, *extra], cwd=base, env=_env(base), capture_output=True, text=True,
                              timeout=600)
        print(f"{name}: {time.perf_counter() - t0:.1f} s")
        return name, proc

    w["cases"] = _cases(w)
    with ThreadPoolExecutor(max_workers=6) as pool:
        w["results"] = dict(pool.map(run, w["cases"].items()))
    w["run_before"], w["run_after"] = before, _tree_hashes(w["run"])
    yield w
    _umount(w["readonly"])
    w["readonly"].chmod(0o755)


CASE_IDS = ["resume on other data", "1e30 in a CSV flight", "NaN weights", "NaN normalizer",
            "window metadata L=5 on L=10 weights", "model name changed", "weight shape changed", "lr=-0.001",
            "scheduler typo",
            "one-row CSV", "point_samples=0", "backend=nonsense", "read-only hydra.run.dir", "binary file named .csv",
            "log of another schema", "unknown group option", "typo'd key", "eval unknown option"]


@pytest.mark.parametrize("case", CASE_IDS)
def test_refused_on_one_line_before_any_work(world, case):
    proc = world["results"][case]
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-3000:])
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr[-3000:]
    for part in world["cases"][case][1]:
        assert part in lines[0], (part, lines[0])
    assert "Traceback" not in proc.stdout + proc.stderr
    slug = "".join(ch if ch.isalnum() else "_" for ch in case)
    assert not (world["base"] / "fresh" / slug).exists(), "a dataset was generated"
    assert not any((world["base"] / "runs" / slug / f).exists() for f in ("checkpoints", "metrics.json", "csv"))


def test_a_refused_resume_leaves_the_earlier_run_as_it_was(world):
    # Hydra rewrites .hydra/ of the run folder before any of our code runs (docs/failure_modes.md).
    changed = {k for k, h in world["run_before"].items() if world["run_after"].get(k) != h
               and not k.startswith(".hydra/")}
    assert not changed and set(world["run_after"]) == set(world["run_before"]), changed


def test_the_training_set_is_recorded_by_content(world):
    """A run's predictor names its dataset by a content key; the same data read again gives the same key."""
    from aermani.data.sources import load
    from aermani.data.store import content_key
    from aermani.runtime.artifact import load_artifact
    from conftest import compose_config
    from omegaconf import OmegaConf

    cfg = compose_config("train", [*TINY_DATA, f"data.root={world['base']}/cache"])
    dataset = load(OmegaConf.to_container(cfg.data, resolve=True))
    assert load_artifact(world["run"] / "predictor").meta["data_key"] == content_key(dataset)
    csv_key = content_key(load({"source": "csv", "path": str(world["good_csv"])}))
    assert csv_key != content_key(dataset) and len(csv_key) == 16


# ------------------------------------------------------------------------------------------------ full disk --
@pytest.fixture
def small_disk(tmp_path):
    """A real 1 MiB file system (tmpfs), or None where this process may not mount one."""
    d = tmp_path / "small"
    mounted = _mount_tmpfs(d, "size=1m")
    yield d if mounted else None
    if mounted:
        _umount(d)


@pytest.mark.parametrize("how", ["real", "injected"])
def test_a_full_disk_while_checkpointing_keeps_the_previous_checkpoint(small_disk, tmp_path, monkeypatch, how):
    """Lightning's checkpoint writer went through the system's temporary folder and copied across file systems;
    a disk that filled mid-copy left a truncated best.ckpt under its final name and torch's 'unexpected pos'
    RuntimeError uncaught."""
    from aermani.errors import UserError
    from aermani.training.checkpoint_io import AtomicCheckpointIO

    if how == "real" and small_disk is None:
        pytest.skip("no tmpfs mount here (not root); the injected case covers the error path")
    folder = small_disk if how == "real" else tmp_path / "plain"
    folder.mkdir(exist_ok=True)
    io = AtomicCheckpointIO()
    small = {"state_dict": {"w": torch.arange(1000.0)}, "global_step": 1}
    path = folder / "best.ckpt"
    io.save_checkpoint(small, path)
    good = path.read_bytes()
    if how == "injected":
        def short_write(obj, f, *a, **k):
            raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 576 vs 534")

        monkeypatch.setattr(torch, "save", short_write)
    big = {"state_dict": {"w": torch.zeros(2_000_000)}, "global_step": 2}  # 8 MB: more than the disk holds
    with pytest.raises(UserError, match=r"best.ckpt: disk full .*previous file is unchanged"):
        io.save_checkpoint(big, path)
    assert path.read_bytes() == good
    assert sorted(p.name for p in folder.iterdir()) == ["best.ckpt"]  # no temporary file left beside it


def test_training_into_a_full_disk_is_one_line_and_leaves_no_partial_checkpoint(small_disk, tmp_path):
    if small_disk is None:
        pytest.skip("no tmpfs mount here (not root)")
    run = small_disk / "run"  # 1 MiB: the logs fit, a 3 MB checkpoint does not
    proc = subprocess.run([PY, TRAIN, *QUICK_TRAIN, f"hydra.run.dir={run}", f"data.root={tmp_path}/datasets",
                           "trainer.max_steps=6"], cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True,
                          timeout=600)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert lines[-1].startswith("error: ") and ".ckpt: disk full" in lines[-1], lines[-3:]
    assert "Traceback" not in proc.stderr and "unexpected pos" not in proc.stderr
    assert not list((run / "checkpoints").glob("*.ckpt")) if (run / "checkpoints").exists() else True
    assert not list(run.rglob("*.tmp")) and not (run / "metrics.json").exists() and not (run / "predictor").exists()


def test_closed_loop_into_a_full_disk_leaves_no_summary_that_looks_finished(small_disk, tmp_path):
    """The disk filled while the closed loop wrote its plots: metrics.json and closed_loop_table.md were left
    behind looking complete."""
    if small_disk is None:
        pytest.skip("no tmpfs mount here (not root)")
    subprocess.run(["mount", "-o", "remount,size=120k", str(small_disk)], check=True)  # room for one plot
    out = small_disk / "closed"
    proc = subprocess.run([PY, EVAL, "model=none", "eval=closed_loop", "eval.trials=1", "eval.payloads_g=[300]",
                           "eval.speeds=[1.0]", "eval.workers=1", "eval.progress=false",
                           "mission.return_and_land=false", "logger=none", f"hydra.run.dir={out}",
                           f"data.root={tmp_path}/datasets"],
                          cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True, timeout=600)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert lines[-1].startswith("error: ") and ".png: disk full" in lines[-1], lines[-3:]
    for summary in ("metrics.json", "closed_loop_table.md", "table.md", "closed_loop_trials.csv"):
        assert not (out / summary).exists(), summary
    for png in out.rglob("*.png"):  # any figure under its final name is whole
        assert png.read_bytes().endswith(b"IEND\xaeB`\x82"), png
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]


def test_closed_loop_trials_are_written_with_the_usual_mode(tmp_path):
    """closed_loop_trials.csv came out 0600 (mkstemp's mode) where every other output is 0644 under umask 022."""
    from aermani.eval.closed_loop import CSV_FIELDS, ClosedLoopConfig, write_outputs

    cfg = ClosedLoopConfig.from_dict({"payloads_g": [300], "speeds": [1.0], "trials": 1, "plots": False})
    row = {k: 0.0 for k in CSV_FIELDS} | {"payload_g": 300.0, "speed": 1.0, "seed": 0, "failed": False,
                                          "failure": ""}
    old = os.umask(0o022)
    try:
        write_outputs([row], {"closed_loop/trials": 1}, cfg, tmp_path, "ASMC")
    finally:
        os.umask(old)
    modes = {p.name: oct(p.stat().st_mode & 0o777) for p in tmp_path.iterdir()}
    assert modes == {"closed_loop_trials.csv": "0o644", "closed_loop_table.md": "0o644", "table.md": "0o644",
                     "metrics.json": "0o644"}


# ---------------------------------------------------------------------------------------- one run per folder --
def test_a_second_run_into_a_busy_folder_is_refused_and_a_dead_runs_lock_is_taken_over(tmp_path):
    """Two train.py runs started at once into one hydra.run.dir clobbered each other's logs and one crashed."""
    run = tmp_path / "run"
    common = [PY, TRAIN, *QUICK_TRAIN, f"hydra.run.dir={run}", f"data.root={tmp_path}/datasets"]
    first = subprocess.Popen([*common, "trainer.max_steps=100000"], cwd=tmp_path, env=_env(tmp_path),
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for(lambda: (run / "train.log").exists() and first.poll() is None, 120, "the first run to start")
        time.sleep(1.0)
        second = subprocess.run([*common, "trainer.max_steps=3"], cwd=tmp_path, env=_env(tmp_path),
                                capture_output=True, text=True, timeout=300)
        assert first.poll() is None, "the first run ended before the second was refused"
    finally:
        os.kill(first.pid, signal.SIGKILL)  # as a crash would: its lock file stays behind
        first.wait()
    lines = second.stderr.strip().splitlines()
    assert second.returncode == 2 and len(lines) == 1, second.stderr[-3000:]
    assert lines[0].startswith("error: ") and f"in use by another run (pid {first.pid}" in lines[0], lines
    assert "hydra.run.dir" in lines[0]
    assert (run / ".run.lock").read_text().strip() == str(first.pid)  # stale now: its holder is dead
    third = subprocess.run([*common, "trainer.max_steps=3"], cwd=tmp_path, env=_env(tmp_path),
                           capture_output=True, text=True, timeout=600)
    assert third.returncode == 0, third.stderr[-3000:]
    assert f"took over the stale lock of pid {first.pid}" in third.stdout + third.stderr
    assert json.loads((run / "metrics.json").read_text())["train/steps"] == 3
    assert not (run / ".run.lock").exists()  # released at the end
