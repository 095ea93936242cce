"""experiments/warm_start.py: a command forked from the warm server computes what the same command line computes as
a fresh process (the real train.py, byte for byte), with its own exit status, environment, directory and log."""

from __future__ import annotations

import json
import os
import signal
import sys

import pytest

from conftest import ROOT, TINY_DATA
from experiments import orchestrator, warm_start

SCRIPT = """import os, sys
print("argv", sys.argv[1:], "threads", os.environ.get("OMP_NUM_THREADS"), "cwd", os.getcwd(), flush=True)
print("to stderr", file=sys.stderr, flush=True)
what = sys.argv[1]
if what == "exit":
    sys.exit(int(sys.argv[2]))
if what == "raise":
    raise ValueError("bad value 7")
if what == "signal":
    os.kill(os.getpid(), 9)
"""


@pytest.fixture
def light(monkeypatch, tmp_path):
    """Servers that preload nothing heavy (a fresh idle pool: each test starts its own), and a script to run."""
    monkeypatch.setattr(warm_start, "PRELOAD", ("json",))
    monkeypatch.setattr(warm_start, "_idle", type(warm_start._idle)())
    script = tmp_path / "script.py"
    script.write_text(SCRIPT)
    return script


def _run(script, log, *args) -> int:
    return orchestrator.execute((sys.executable, str(script), *args), log)


def test_a_forked_command_has_its_exit_status_environment_directory_and_log(light, tmp_path):
    log = tmp_path / "logs" / "a.log"
    assert _run(light, log, "exit", "3") == 3
    text = log.read_text()
    assert f"argv ['exit', '3'] threads 1 cwd {ROOT}" in text and "to stderr" in text
    assert _run(light, log, "exit", "0") == 0 and "argv ['exit', '0']" in log.read_text()  # the log is rewritten
    assert "argv ['exit', '3']" not in log.read_text()
    assert _run(light, log, "raise") == 1 and "ValueError: bad value 7" in log.read_text()
    assert _run(light, log, "signal") == 128 + signal.SIGKILL
    assert warm_start._idle.qsize() == 1  # one server ran them all, one after the other


def test_a_server_killed_from_outside_is_replaced_and_the_command_runs_again(light, tmp_path):
    assert _run(light, tmp_path / "a.log", "exit", "0") == 0
    (server,) = [warm_start._idle.get()]
    warm_start._idle.put(server)
    os.kill(server.process.pid, 9)
    server.process.wait()
    assert _run(light, tmp_path / "b.log", "exit", "5") == 5
    assert "argv ['exit', '5']" in (tmp_path / "b.log").read_text()


def test_what_is_not_this_interpreter_running_a_script_or_module_runs_as_a_plain_subprocess(light, tmp_path):
    assert not warm_start.runnable(("bash", "-c", "exit 4")) and not warm_start.runnable((sys.executable, "-c", "1"))
    assert warm_start.runnable((sys.executable, "-m", "aermani.data.generate"))
    assert orchestrator.execute(("bash", "-c", "echo plain; exit 4"), tmp_path / "p.log") == 4
    assert (tmp_path / "p.log").read_text() == "plain\n" and warm_start._idle.qsize() == 0


def test_off_every_command_is_a_plain_subprocess(light, tmp_path, monkeypatch):
    monkeypatch.setenv("AERMANI_WARM_START", "0")
    assert _run(light, tmp_path / "a.log", "exit", "2") == 2 and warm_start._idle.qsize() == 0


def test_train_py_forked_from_the_warm_server_writes_the_same_run_as_a_fresh_process(tmp_path, monkeypatch, cli_root):
    """The real preload (torch, Lightning, aermani) and the real train.py: the same metrics but the wall time, and
    the same weights, byte for byte."""
    monkeypatch.setattr(warm_start, "_idle", type(warm_start._idle)())
    runs = {}
    for mode in ("1", "0"):
        monkeypatch.setenv("AERMANI_WARM_START", mode)
        run = tmp_path / f"warm{mode}"
        command = (sys.executable, "train.py", "model=mlp", "trainer.max_steps=6", "trainer.val_check_interval=3",
                   "logger=csv", *TINY_DATA, f"data.root={cli_root}/datasets", f"hydra.run.dir={run}")
        log = tmp_path / f"warm{mode}.log"
        assert orchestrator.execute(command, log) == 0, log.read_text()
        metrics = json.loads((run / "metrics.json").read_text())
        metrics.pop("train/wall_s")
        runs[mode] = metrics, (run / "predictor" / "model.safetensors").read_bytes()
    assert runs["1"] == runs["0"] and runs["1"][0]["train/steps"] == 6
