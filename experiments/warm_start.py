"""Run a plan's command lines in processes forked from one that has imported torch and Lightning already.

A short train.py or evaluate.py spends several seconds of CPU importing torch, Lightning and what Lightning pulls in
(torchmetrics, transformers, torch._dynamo) before its first step, and a benchmark runs a few hundred of them.
A warm server (``python -m experiments.warm_start <modules>``, one per orchestrator worker) imports those modules
once, then forks once per command: the fork takes the command's environment, working directory and log (its stdout and
stderr), runs the script or module as __main__ and exits with its status, so it computes what the same command line
run from a shell computes. A command that is not this interpreter running a script or a module (``python X.py
...``, ``python -m M ...``) runs as a plain subprocess, and so does every command under AERMANI_WARM_START=0.

The protocol: one JSON line per command on the server's stdin ({"args", "log", "cwd", "env"}), one JSON line
back ({"status"}) on the stdout it started with; everything else the server or a fork prints goes elsewhere.
"""

from __future__ import annotations

import atexit
import importlib
import json
import os
import queue
import runpy
import subprocess
import sys
import traceback
from pathlib import Path

PRELOAD = ("torch", "lightning.pytorch", "aermani.apps")
_idle: queue.SimpleQueue = queue.SimpleQueue()  # servers not running a command


def enabled() -> bool:
    return os.environ.get("AERMANI_WARM_START", "1") != "0"


def runnable(command: tuple[str, ...]) -> bool:
    """Whether the command is this interpreter running a script (X.py ...) or a module (-m M ...)."""
    return (len(command) >= 2 and command[0] == sys.executable
            and (command[1].endswith(".py") or (command[1] == "-m" and len(command) >= 3)))


class Server:
    """One warm server process: its commands one at a time."""

    def __init__(self, cwd: Path, env: dict[str, str]):
        # started with the commands' environment, so torch is imported there with one thread as in the commands
        self.process = subprocess.Popen([sys.executable, "-m", "experiments.warm_start", *PRELOAD], cwd=cwd, env=env,
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def run(self, args: list[str], log: Path, cwd: Path, env: dict[str, str]) -> int | None:
        """The command's exit status; None when the server itself is gone."""
        try:
            self.process.stdin.write(json.dumps({"args": args, "log": str(log), "cwd": str(cwd), "env": env}) + "\n")
            self.process.stdin.flush()
            reply = self.process.stdout.readline()
        except (BrokenPipeError, OSError):
            return None
        return json.loads(reply)["status"] if reply else None


def execute(command: tuple[str, ...], log: Path, cwd: Path, env: dict[str, str]) -> int:
    """Run ``command`` (runnable) in a fork of an idle warm server (a new one when none is idle); its exit
    status."""
    try:
        server = _idle.get_nowait()
    except queue.Empty:
        server = Server(cwd, env)
    status = server.run(list(command[1:]), log, cwd, env)
    if status is None:  # the server died (killed from outside): this command once more in a fresh one
        server = Server(cwd, env)
        status = server.run(list(command[1:]), log, cwd, env)
    _idle.put(server)
    return 1 if status is None else status


def _run_command(args: list[str], log: str, cwd: str, env: dict[str, str]) -> int:
    """In the fork: the command's environment, directory and log, then its script or module as __main__; its exit
    status (SystemExit's code, 1 after an uncaught exception)."""
    os.chdir(cwd)
    os.environ.clear()
    os.environ.update(env)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    os.close(null)
    code = 0
    try:
        if args[0] == "-m":
            sys.argv = [args[1], *args[2:]]
            runpy.run_module(args[1], run_name="__main__", alter_sys=True)
        else:
            sys.argv = list(args)
            sys.path[0] = str(Path(args[0]).resolve().parent)
            runpy.run_path(args[0], run_name="__main__")
    except SystemExit as e:
        if e.code is None or isinstance(e.code, int):
            code = e.code or 0
        else:
            print(e.code, file=sys.stderr)
            code = 1
    except BaseException:
        traceback.print_exc()
        code = 1
    finally:
        atexit._run_exitfuncs()  # what a process that ends normally runs (logging's flush, W&B's finish)
        sys.stdout.flush()
        sys.stderr.flush()
    return code


def serve(preload: list[str]) -> None:
    """The server: import ``preload``, then fork one process per request line and reply with its exit status."""
    replies = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)  # what the imports print (pybullet's banner, warnings) must not reach the replies
    for name in preload:
        importlib.import_module(name)
    for line in sys.stdin:
        request = json.loads(line)
        pid = os.fork()
        if pid == 0:
            os._exit(_run_command(request["args"], request["log"], request["cwd"], request["env"]))
        _, status = os.waitpid(pid, 0)
        code = os.waitstatus_to_exitcode(status)
        replies.write(json.dumps({"status": code if code >= 0 else 128 - code}) + "\n")
        replies.flush()


if __name__ == "__main__":
    serve(sys.argv[1:])
