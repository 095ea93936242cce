"""The experiment plans and their orchestrator: the same command lines as the runners they replaced, the skip rule,
the lock, a failure that stops only what needs it, the refusal of bad flags, and one run through the real CLI."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import ROOT
from experiments import orchestrator
from experiments.orchestrator import Job, Step, is_done
from experiments.plans import benchmark, real_nanobench, study, zoo
from experiments.runs import read_metrics
from fake_commands import fake

CAPTURED = ROOT / "tests" / "data" / "plan_commands"  # what the replaced runners ran (capture.sh there)
OLD_ROWS = [r for r in benchmark.ROWS if r not in benchmark.ORACLES]  # the rows benchmark.sh had
EXCERPT = ROOT / "tests" / "data" / "nanobench"
CAPTURE_RATES = {("model=gp",): 0.01}


def _captured(name: str, **values: str) -> list[str]:
    """The command lines of a captured file (its first line says how it was made), placeholders filled in; a run's
    artifact, predictor.pt when they were captured, is the predictor folder runs write since."""
    lines = [line.replace("/predictor.pt", "/predictor") for line in (CAPTURED / name).read_text().splitlines()[1:]]
    for key, value in values.items():
        lines = [line.replace("{" + key + "}", value) for line in lines]
    return lines


def _folder(line: str, key: str) -> str | None:
    """The run folder a command line names by ``key`` (hydra.run.dir= or ckpt_path=), its predictor left off."""
    word = next((w for w in line.split() if w.startswith(key)), None)
    return None if word is None else word.split("=", 1)[1].removesuffix("/predictor")


def _scored_after_the_last_budget(lines: list[str]) -> list[str]:
    """The replaced runners scored a run at each budget; the plans score it once, after its last: the captured lines
    without a scoring that a later training of the same run follows."""
    trained_later = [{_folder(ln, "hydra.run.dir=") for ln in lines[i + 1:] if ln.startswith("train.py")}
                     for i in range(len(lines))]
    return [ln for i, ln in enumerate(lines) if not (ln.startswith("evaluate.py")
                                                      and _folder(ln, "ckpt_path=") in trained_later[i])]


def _in_dependency_order(lines: list[str]) -> bool:
    """Each run is scored after its last training, and each model trains after every search run of its model."""
    for i, line in enumerate(lines):
        later = lines[i + 1:]
        if line.startswith("evaluate.py") and _folder(line, "ckpt_path=") in {
                _folder(ln, "hydra.run.dir=") for ln in later if ln.startswith("train.py")}:
            return False
        if "/lr_search/" in line:
            model = _folder(line, "hydra.run.dir=").rsplit("/", 1)[1].rsplit("_lr", 1)[0]
            if any(f"/train/{model}_s" in ln or f"/train/oracle_{model}_s" in ln for ln in lines[:i]):
                return False
    return True


@pytest.fixture
def recorded(monkeypatch) -> list[str]:
    """The command lines the orchestrator runs, the interpreter left out; train.py and evaluate.py are stand-ins
    (tests/fake_commands.py, the same as the capture's), every other command does nothing."""
    calls = []

    def execute(command, log: Path) -> int:
        words = list(command[1:])
        calls.append(shlex.join(words))
        if words[0] in ("train.py", "evaluate.py"):
            fake(words)
        log.parent.mkdir(parents=True, exist_ok=True)
        log.write_text("")
        return 0

    monkeypatch.setattr(orchestrator, "execute", execute)
    # the rates the configs gave when the command lines were captured (the GP's default has moved since, 49e53cc)
    config_lr = zoo.config_lr
    monkeypatch.setattr(zoo, "config_lr", lambda o: CAPTURE_RATES.get(o, None) or config_lr(o))
    return calls


def test_the_benchmark_plan_runs_what_benchmark_sh_ran(tmp_path, recorded):
    """The lr search, the controller alone, every run's train / open loop / closed loop, and gpt2's doubled budget
    (its stand-in curve still falls at 500 steps) continued and scored only then; gp and gpt2 at the slow seed only.
    The same command lines as the runner, in an order that respects what each needs."""
    out = tmp_path / "out"
    assert benchmark.main(["--seeds", "0", "1", "--slow-seeds", "1", "--steps", "500", "--max-steps", "4000",
                           "--trials", "2", "--jobs", "1", "--lr-steps", "250", "--lr-factors", "1", "3",
                           "--out", str(out), "--results-dir", str(tmp_path / "results"), "--models", *OLD_ROWS]) == 0
    want = _scored_after_the_last_budget(_captured("benchmark.txt", out=str(out)))
    assert sorted(recorded) == sorted(want) and len(recorded) == len(want) and _in_dependency_order(recorded)
    assert len(want) == len(_captured("benchmark.txt", out=str(out))) - 2  # gpt2_s1 not flown or scored at 500
    assert (out / "budgets.txt").read_text() == "gpt2 1000\n"
    assert (out / "lr_choice.txt").read_text().splitlines() == [
        "diffusion 0.0006", "gp 0.01", "gpt2 0.0009", "mlp 0.003", "regime_diffusion 0.0006"]  # nearest 0.002
    summary = (tmp_path / "results" / "benchmark_summary.md").read_text()
    assert "| GPT-2 | 1 | 1000 |" in summary and "| SysID | 2 | fit |" in summary
    assert {p.name for p in (tmp_path / "results").iterdir()} == {"lr_search.md", "benchmark_tables.md",
                                                                   "benchmark_summary.md"}
    recorded.clear()  # rerun: everything is done, only the data step (the simulator's cache says) runs again
    assert benchmark.main(["--seeds", "0", "1", "--slow-seeds", "1", "--steps", "500", "--max-steps", "4000",
                           "--trials", "2", "--jobs", "2", "--lr-steps", "250", "--lr-factors", "1", "3",
                           "--out", str(out), "--results-dir", str(tmp_path / "results"), "--models", *OLD_ROWS]) == 0
    assert recorded == ["-m aermani.data.generate"]


def test_the_benchmarks_oracle_rows_see_the_regime_in_training_and_scoring_and_never_fly(tmp_path, recorded):
    out = tmp_path / "out"
    assert benchmark.main(["--seeds", "0", "--models", "mlp", "oracle_mlp", "oracle_diffusion", "diffusion",
                           "--steps", "500", "--lr-factors", "1", "--trials", "2", "--jobs", "1", "--out", str(out),
                           "--results-dir", str(tmp_path / "results")]) == 0
    oracle = shlex.quote("data.oracle_inputs=[payload_mass,attached]")  # as the recorded lines spell it
    for name in ("oracle_mlp", "oracle_diffusion"):
        lines = [line for line in recorded if f"/{name}_s0" in line]
        assert [line.split()[0] for line in lines] == ["train.py", "evaluate.py"]  # no closed loop
        assert all(oracle in line for line in lines), lines
        model = name.removeprefix("oracle_")
        plain = next(line for line in recorded if line.startswith("train.py") and f"/{model}_s0" in line)
        # the same training as its model's row (its searched rate, its budget) but for the inputs and the folder
        assert plain.replace(f"{model}_s0", f"{name}_s0") == lines[0].replace(f" {oracle}", "")
    assert not any(oracle in line for line in recorded if "oracle_" not in line)


@pytest.mark.parametrize("captured, argv", [
    ("real_nanobench.txt", ["--splits", "controller", "path", "--seeds", "0", "1", "--slow-seeds", "1", "--steps",
                            "300", "--max-steps", "1200", "--val-every", "100", "--lr-steps", "200", "--lr-factors",
                            "1", "10", "--eval-stride", "5", "--jobs", "1"]),
    ("real_nanobench_no_slow.txt", ["--splits", "battery", "--seeds", "2", "--slow-seeds", "--steps", "200",
                                    "--max-steps", "200", "--lr-steps", "100", "--jobs", "1"])])
def test_the_real_data_plan_runs_what_real_nanobench_sh_ran(tmp_path, recorded, captured, argv):
    """Rates and budgets from the first split (gpt2 doubled twice, on every split), the oracle rows at their model's
    rate, closed-form fits at the first seed only; no slow seed: gp and gpt2 neither searched nor trained."""
    out, data = tmp_path / "out", tmp_path / "release"
    data.mkdir()
    (data / "flight.csv").write_text("t\n")
    assert real_nanobench.main([*argv, "--data", str(data), "--out", str(out)]) == 0
    want = _scored_after_the_last_budget(_captured(captured, out=str(out), data=str(data)))
    assert sorted(recorded) == sorted(want) and _in_dependency_order(recorded)
    assert (out / f"table_{argv[1]}.md").is_file()


def test_the_study_plan_runs_what_run_py_planned(tmp_path, capsys):
    """train.py / evaluate.py lines and the links of `--study all` as the runner it replaced (study/run.py) planned
    them."""
    argv = ["--study", "all", "--seeds", "0", "1", "--steps", "50", "--trials", "2", "--jobs", "2", "--root",
            str(tmp_path), "--override", "data.segment_s=4", "--train-override", "threads=1", "--eval-override",
            "eval.workers=1", "--open-loop-override", "eval.n_samples=4", "--closed-loop-override", "eval.plots=false",
            "--dry-run"]
    assert study.main(argv) == 0
    commit = study.git_commit(ROOT)

    def runs(lines):
        words = [shlex.split(line.split("] ", 1)[1]) for line in lines if "] " in line]
        return [shlex.join(w[1:]) for w in words if w[1:2] in (["train.py"], ["evaluate.py"])]

    printed = capsys.readouterr().out.replace(sys.executable, "python").splitlines()
    want = _captured("study.txt", out=str(tmp_path), commit=commit, root=str(ROOT))
    # per seed: 11 trained runs x (train, open loop, closed loop), the controller alone, 5 DDIM-5 scorings (K study)
    assert runs(printed) == runs(want) and len(runs(want)) == 2 * (11 * 3 + 1 + 5)
    assert [ln for ln in printed if ln.startswith("[link]")] == [ln for ln in want if ln.startswith("[link]")]
    bench = next(ln for ln in printed if ln.startswith("[history_L10_s0 bench]"))
    assert f"-m experiments.bench_inference --checkpoint {tmp_path}/history/L10_s0/predictor " in bench
    assert bench.endswith(f"--jsonl {tmp_path}/history/L10_s0/bench/latency.jsonl")
    assert not (tmp_path / "history").exists()  # a dry run writes nothing


# -- the skip rule ------------------------------------------------------------------------------------------------
def _stamp(path: Path, t: float, text: str = "{}") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    os.utime(path, (t, t))
    return path


def test_a_step_is_done_when_its_output_exists_is_newer_than_its_input_and_reports_its_budget(tmp_path):
    now = time.time()
    predictor = _stamp(tmp_path / "predictor.pt", now - 100, "")
    metrics = tmp_path / "metrics.json"
    assert not is_done(metrics)  # not run
    _stamp(metrics, now - 50, json.dumps({"train/steps": 3000}))
    assert is_done(metrics) and is_done(metrics, predictor)
    assert is_done(metrics, at_least=(("train/steps", 3000),))
    assert not is_done(metrics, at_least=(("train/steps", 6000),))  # short of a raised budget: continue it
    assert not is_done(metrics, at_least=(("closed_loop/trials", 5),))  # does not report it at all
    os.utime(predictor, (now, now))
    assert not is_done(metrics, predictor)  # stale: trained further since it was scored
    assert not is_done(metrics, tmp_path / "missing.pt")  # scored a predictor that is gone
    folder = tmp_path / "run" / "predictor"  # the artifact folder training writes: compared by its own time
    folder.mkdir(parents=True)
    os.utime(folder, (now - 100, now - 100))
    assert is_done(metrics, folder)
    os.utime(folder, (now + 100, now + 100))
    assert not is_done(metrics, folder)
    _stamp(metrics, now + 10, '{"train/steps": 30')  # unreadable: redo it
    assert is_done(metrics, predictor) and not is_done(metrics, at_least=(("train/steps", 1),))
    assert not is_done(None)  # a step with no output always runs


def test_a_run_of_the_old_format_trained_on_is_scored_through_the_folder_it_will_write(tmp_path):
    a = real_nanobench.parse_args(["--data", str(EXCERPT), "--out", str(tmp_path), "--splits", "path", "--seeds", "0",
                                   "--models", "mlp"])
    run = tmp_path / "path" / "train" / "mlp_s0"
    run.mkdir(parents=True)
    (run / "predictor.pt").write_bytes(b"")  # written before artifacts were folders
    (run / "metrics.json").write_text(json.dumps({"train/steps": 600}))

    def scored(budget: int) -> str:
        (job,) = real_nanobench.jobs(a, {"mlp": "0.001"}, {"mlp": budget})
        return next(w for w in job.steps[1].command if w.startswith("ckpt_path="))

    assert scored(600) == f"ckpt_path={run / 'predictor.pt'}"  # done: the artifact it holds
    assert scored(1200) == f"ckpt_path={run / 'predictor'}"  # trains on first, and then holds a predictor folder


def test_a_job_whose_lock_another_process_holds_is_skipped(tmp_path, recorded, capsys):
    locks = tmp_path / "locks"
    locks.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'w'); "
                               "fcntl.flock(f, fcntl.LOCK_EX); print('held', flush=True); time.sleep(600)",
                               str(locks / "mlp_s0")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"
        step = Step("train", ("python", "train.py", f"hydra.run.dir={tmp_path / 'run'}"), tmp_path / "run.log")
        assert orchestrator.run([Job("mlp_s0", (step,)), Job("gp_s0", (step,))], 2, locks) == []
    finally:
        holder.kill()
        holder.wait()
    assert len(recorded) == 1  # gp_s0 ran; mlp_s0 was left to the other process
    assert "mlp_s0: being worked on by another process, skipped" in capsys.readouterr().out
    assert orchestrator.run([Job("mlp_s0", (step,))], 1, locks) == [] and len(recorded) == 2  # released: it runs


def _fake_jobs(monkeypatch, body) -> list[str]:
    """run_job replaced by ``body(job)``; the names of the jobs in the order they started."""
    started = []

    def run_job(job, locks):
        started.append(job.name)
        return body(job)

    monkeypatch.setattr(orchestrator, "run_job", run_job)
    return started


def test_the_scheduler_starts_the_highest_priority_first_and_follows_up_a_group_once_it_finished(tmp_path,
                                                                                                 monkeypatch):
    started = _fake_jobs(monkeypatch, lambda job: [f"{job.name} train"] if job.name == "bad" else [])
    scheduler = orchestrator.Scheduler(1, tmp_path / "locks")
    followed = []

    def then():
        followed.append(list(started))
        scheduler.submit([Job("next", ())], lambda: followed.append("end"))

    scheduler.submit([Job("low", ())], priority=0)
    scheduler.submit([Job("high", ()), Job("bad", ())], then, priority=2)
    scheduler.submit([], lambda: followed.append("empty"))  # an empty group is followed up at once
    assert scheduler.wait() == ["bad train"]
    assert started == ["high", "bad", "low", "next"] or started == ["high", "bad", "next", "low"]
    assert followed[0] == "empty" and followed[1][:2] == ["high", "bad"] and followed[-1] == "end"


def test_the_scheduler_has_no_barrier_a_group_s_follow_up_runs_beside_a_slower_group(tmp_path, monkeypatch):
    """With two workers, the long job of one group is still running when another group's follow-up work runs and
    finishes: that work releases the long job (a barrier between the groups would hold it to the timeout)."""
    released = threading.Event()

    def body(job):
        if job.name == "long":
            assert released.wait(30), "the follow-up's job never ran beside the long job"
        if job.name == "follow_up":
            released.set()
        return []

    started = _fake_jobs(monkeypatch, body)
    scheduler = orchestrator.Scheduler(2, tmp_path / "locks")
    scheduler.submit([Job("long", ())])
    scheduler.submit([Job("short", ())], lambda: scheduler.submit([Job("follow_up", ())]))
    assert scheduler.wait() == [] and sorted(started) == ["follow_up", "long", "short"]


def test_a_failure_stops_only_the_steps_that_need_it_and_the_rest_goes_on(tmp_path, monkeypatch, capsys):
    ran = []

    def execute(command, log):
        ran.append(command[0])
        log.write_text("line 1\nTraceback: the last lines are shown\n")
        return 3 if command[0] in ("train_a", "score_b") else 0

    monkeypatch.setattr(orchestrator, "execute", execute)

    def job(name):
        return Job(name, (Step("train", (f"train_{name}",), tmp_path / f"train_{name}.log"),
                          Step("score", (f"score_{name}",), tmp_path / f"score_{name}.log", needs="train"),
                          Step("fly", (f"fly_{name}",), tmp_path / f"fly_{name}.log", needs="train")))

    assert orchestrator.run([job("a"), job("b")], 1, tmp_path / "locks") == ["a train", "b score"]
    assert ran == ["train_a", "train_b", "score_b", "fly_b"]  # b's flight needs its training only
    out = capsys.readouterr().out
    assert f"train a: FAILED (exit status 3), see {tmp_path / 'train_a.log'}\n    line 1\n    Traceback" in out
    assert "score a: not run, train did not succeed" in out and "fly a: not run, train did not succeed" in out


def test_a_failed_step_makes_the_plans_exit_status_1(tmp_path, monkeypatch):
    monkeypatch.setattr(orchestrator, "execute", lambda command, log: int("train.py" in command))
    assert benchmark.main(["--models", "none", "--out", str(tmp_path), "--results-dir", str(tmp_path)]) == 0
    assert benchmark.main(["--models", "mlp", "--seeds", "0", "--lr-factors", "1", "--out", str(tmp_path),
                           "--results-dir", str(tmp_path)]) == 1


# -- bad flags ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("plan, argv, line", [
    (benchmark, ["--seeds", "0", "0"], "--seeds 0 0: give distinct seeds >= 0"),
    (benchmark, ["--seeds", "-1"], "--seeds -1: give distinct seeds >= 0"),
    (benchmark, ["--slow-seeds", "5"], "--slow-seeds 5: each must be one of --seeds (0 1 2)"),
    (benchmark, ["--models", "mlp", "transformer"], "--models transformer: not allowed; choose from none "
                                                    "asmc_integral regime_diffusion diffusion mlp linear_frame "
                                                    "linear_window sysid gp gpt2 oracle_diffusion oracle_mlp"),
    (benchmark, ["--steps", "0"], "--steps 0: must be >= 1"),
    (benchmark, ["--steps", "600", "--max-steps", "300"], "--max-steps 300: must be >= --steps (600)"),
    (benchmark, ["--trials", "0"], "--trials 0: must be >= 1"),
    (benchmark, ["--jobs", "0"], "--jobs 0: must be >= 1"),
    (benchmark, ["--lr-factors", "1", "-3"], "--lr-factors 1.0 -3.0: each must be > 0"),
    (benchmark, ["--lr-steps", "abc"], "argument --lr-steps: invalid int value: 'abc'"),
    (benchmark, ["--override", "trainer.max_steps"], "--override trainer.max_steps: give Hydra overrides KEY=VALUE"),
    (benchmark, ["everything"], "stage everything: not allowed; choose from all tables"),
    (real_nanobench, [], "the following arguments are required: --data"),
    (real_nanobench, ["--data", "docs"], "--data docs: not a folder of NanoBench logs (no *.csv or *.csv.gz under it)"),
    (real_nanobench, ["--data", str(EXCERPT), "--splits", "path", "random"],
     "--splits random: not allowed; choose from path speed controller battery"),
    (real_nanobench, ["--data", str(EXCERPT), "--eval-stride", "0"], "--eval-stride 0: must be >= 1"),
    (real_nanobench, ["--data", str(EXCERPT), "--val-every", "0"], "--val-every 0: must be >= 1"),
    (study, ["--study", "size"], "--study size: not allowed; choose from history steps embed all"),
    (study, ["--study", "steps", "--seeds", "1", "1"], "--seeds 1 1: give distinct seeds >= 0"),
    (study, ["--study", "steps", "--bench-calls", "0"], "--bench-calls 0: must be >= 1"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_a_bad_flag_is_refused_in_one_line_before_any_work(plan, argv, line, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    monkeypatch.setattr(orchestrator, "execute", lambda command, log: pytest.fail(f"ran {command}"))
    with pytest.raises(SystemExit) as refused:
        plan.main([*argv, "--out" if plan is not study else "--root", str(tmp_path / "out")])
    assert refused.value.code == 2 and capsys.readouterr().err == f"error: {line}\n"
    assert not (tmp_path / "out").exists()


def test_the_real_cli_refuses_in_one_line_with_exit_status_2(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "experiments.plans.benchmark", "--steps", "0", "--out", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert (proc.returncode, proc.stderr, proc.stdout) == (2, "error: --steps 0: must be >= 1\n", "")


# -- end to end ---------------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_the_real_data_plan_end_to_end_through_its_cli_on_the_tests_flights(tmp_path):
    """Two models (mlp, the frame ridge), one seed, a few steps on the excerpt of two NanoBench flights: search,
    train, score, tables; a rerun finds everything done."""
    command = [sys.executable, "-m", "experiments.plans.real_nanobench", "--data", str(EXCERPT), "--splits",
               "controller", "--models", "mlp", "linear_frame", "--seeds", "0", "--steps", "4", "--max-steps", "4",
               "--val-every", "2", "--lr-steps", "2", "--lr-factors", "1", "--jobs", "2", "--out",
               str(tmp_path / "out"), "--override", "data.batch_size=32"]
    # from another directory: the repository root importable, the runs under --out, the data cache under tmp_path
    env = {**os.environ, "AERMANI_ROOT": str(tmp_path), "WANDB_MODE": "offline",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    first = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    out = tmp_path / "out"
    for run in ("mlp_s0", "linear_frame_s0"):
        assert read_metrics(out / "controller" / "open_loop" / run)["open_loop/rmse_norm"] > 0
    assert read_metrics(out / "controller" / "train" / "mlp_s0")["train/steps"] == 4
    assert (out / "lr_choice.txt").read_text().startswith("mlp ")
    table = (out / "table_controller.md").read_text()
    assert "| DNN |" in table and "| Linear (frame) |" in table
    again = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    # the search, and per run its training job and its scoring job (its training, its open loop)
    assert again.returncode == 0 and again.stdout.count("done, skipped") == 7
