"""The ablation study's tooling (experiments/study, experiments/plans/study.py): the runner's plan, the aggregator's
statistics, the figures."""

from __future__ import annotations

import importlib
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT, TINY_DATA, cli



def _script(name: str, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "WANDB_MODE": "offline", "WANDB_SILENT": "true", "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", f"experiments.study.{name}", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


def _module(name: str):
    return importlib.import_module(f"experiments.study.{name}")


def _plan(*args: str) -> subprocess.CompletedProcess:
    """python -m experiments.plans.study, the study's runner."""
    return subprocess.run([sys.executable, "-m", "experiments.plans.study", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)


def test_dry_run_plans_every_setting_and_seed_with_the_zero_point(tmp_path):
    proc = _plan("--study", "history", "--seeds", "0", "1", "--steps", "50", "--trials", "2", "--root", str(tmp_path),
                 "--dry-run")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    train = [ln for ln in lines if " train] " in ln]
    assert len(train) == (4 + 1) * 2  # L in {1, 5, 10, 20} and no encoder, two seeds
    for L in (1, 5, 10, 20):
        for seed in (0, 1):
            assert sum(f"window.history={L} " in ln and f"seed={seed} " in ln and "model=regime_diffusion" in ln
                       for ln in train) == 1
    zero = [ln for ln in train if "model=diffusion " in ln]
    assert len(zero) == 2 and all("embed_dim" not in ln for ln in zero)
    assert all("trainer.max_steps=50 " in ln and "logger.wandb.group=history" in ln for ln in train)
    closed = [ln for ln in lines if " closed_loop] " in ln]
    assert len(closed) == 6 * 2  # every model run plus the controller alone
    assert sum("model=none" in ln for ln in closed) == 2
    assert all("eval.payloads_g=[500]" in ln and "eval.trials=2" in ln for ln in closed)
    evals = [ln for ln in lines if " closed_loop] " in ln or " open_loop] " in ln]
    assert all("logger.wandb.job_type=eval" in ln and "++logger.wandb.config={git_commit:" in ln for ln in evals)
    figures = next(ln for ln in lines if ln.startswith("[report figures]"))
    assert f"--regime {tmp_path}/history/L10_s0/predictor" in figures
    assert f"--plain {tmp_path}/history/no_encoder_s0/predictor" in figures and "asmc_s0/closed_loop" in figures
    assert sum(ln.startswith(("[report aggregate_history]", "[report dashboard_history]")) for ln in lines) == 2
    assert next(ln for ln in lines if ln.startswith("[report aggregate_history]")).endswith("--wandb")
    assert not (tmp_path / "history").exists()  # a dry run writes nothing


@pytest.mark.parametrize("name", ["history", "steps", "embed"])
def test_the_study_grids_are_the_ablation_experiments_sweeps(name):
    """The plan's values and seeds are what `train.py -m experiment=ablation_<name>` sweeps, as Hydra composes it,
    and each setting's overrides train that point of the sweep."""
    from conftest import compose_config

    grid = _module("grid")
    study = grid.STUDIES[name]
    sweep = compose_config("train", [f"experiment=ablation_{name}"], hydra=True).hydra.sweeper.params
    assert set(sweep) == {"seed", study.override}
    assert study.values == tuple(int(v) for v in sweep[study.override].split(","))
    assert study.seeds == tuple(int(v) for v in sweep.seed.split(","))
    for run in grid.setting_runs(study, seed=study.seeds[-1]):
        if run.model == "regime_diffusion":
            assert f"{study.override}={run.setting[len(study.symbol):]}" in run.train_overrides()
    assert grid.PAPER == {"L": 10, "K": 20, "E": 32}  # the shipped defaults are the paper's choice


def test_all_studies_train_shared_settings_once(tmp_path):
    proc = _plan("--study", "all", "--seeds", "0", "--root", str(tmp_path), "--dry-run")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    # per seed: L 1/5/10/20 + zero, K 5/10/50 (K20 = L10), E 8/16/64 (E32 = L10)
    assert len(re.findall(r" train\] ", out)) == 11
    assert f"{tmp_path}/steps/K20_s0 -> ../history/L10_s0" in out
    assert f"{tmp_path}/embed/no_encoder_s0 -> ../history/no_encoder_s0" in out
    # the K study times every K (and the zero point), whichever study's folder trained it
    benches = re.findall(r" bench\] .*--checkpoint (\S+)/predictor", out)
    assert sorted(Path(b).name for b in benches) == ["K10_s0", "K50_s0", "K5_s0", "L10_s0", "no_encoder_s0"]


@pytest.mark.parametrize("args, line", [
    (["--study", "size"], "--study size: not allowed; choose from history steps embed all"),
    (["--study", "steps", "--steps", "0"], "--steps 0: must be >= 1"),
    (["--study", "steps", "--seeds", "1", "1"], "--seeds 1 1: give distinct seeds >= 0")])
def test_runner_refuses_bad_values_in_one_line(args, line):
    proc = _plan(*args, "--dry-run")
    assert (proc.returncode, proc.stderr) == (2, f"error: {line}\n")


def test_finished_steps_are_skipped_and_stale_ones_redone(tmp_path):
    from experiments.plans import study as runner

    grid = _module("grid")
    args = runner.parse_args(["--study", "history", "--steps", "50", "--trials", "3", "--root", str(tmp_path)])
    r = grid.planned(["history"], [0])[0]
    steps = {step.name: step for step in runner.job(r, args, "abc", timed=False).steps}
    folder = r.folder(tmp_path)
    assert not steps["train"].done()
    (folder / "predictor").mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps({"train/steps": 20}))
    assert not steps["train"].done()  # trained less than asked: resume
    (folder / "metrics.json").write_text(json.dumps({"train/steps": 50}))
    assert steps["train"].done()
    (folder / "closed_loop").mkdir()
    (folder / "closed_loop" / "metrics.json").write_text(json.dumps({"closed_loop/trials": 1}))
    assert not steps["closed_loop"].done()  # fewer trials than asked
    (folder / "closed_loop" / "metrics.json").write_text(json.dumps({"closed_loop/trials": 3}))
    assert steps["closed_loop"].done()
    later = time.time() + 10
    os.utime(folder / "predictor", (later, later))
    assert not steps["closed_loop"].done()  # trained further since it was evaluated
    old = grid.planned(["history"], [1])[0]  # a run folder from before the artifact folder: its predictor.pt is scored
    old.folder(tmp_path).mkdir(parents=True)
    (old.folder(tmp_path) / "predictor.pt").write_bytes(b"x")
    step = next(s for s in runner.job(old, args, "abc", timed=False).steps if s.name == "closed_loop")
    assert step.newer_than == old.folder(tmp_path) / "predictor.pt" and "predictor.pt" in " ".join(step.command)


def _fake_run(root: Path, name: str, open_loop: dict, closed: dict | None = None, steps: int = 50):
    folder = root / name
    (folder / "open_loop").mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps({"train/steps": steps, "train/wall_s": 10.0}))
    (folder / "open_loop" / "metrics.json").write_text(json.dumps(open_loop))
    if closed:
        (folder / "closed_loop").mkdir()
        (folder / "closed_loop" / "metrics.json").write_text(json.dumps(closed))
    return folder


def test_aggregator_mean_and_std_over_seeds(tmp_path):
    study = tmp_path / "history"
    _fake_run(study, "L5_s0", {"open_loop/rmse_norm": 1.0, "open_loop/rmse_norm/H1": 9.0,
                               "open_loop_events/grasp/rmse_norm": 2.0},
              {"closed_loop/p500_v1.0/rmse_mean": 0.2, "closed_loop/wall_s": 5.0})
    _fake_run(study, "L5_s1", {"open_loop/rmse_norm": 3.0, "open_loop_events/grasp/rmse_norm": 4.0},
              {"closed_loop/p500_v1.0/rmse_mean": 0.4, "closed_loop/wall_s": 5.0})
    _fake_run(study, "no_encoder_s0", {"open_loop/rmse_norm": 5.0})
    out = tmp_path / "results"
    proc = _script("aggregate", str(study), "--out-dir", str(out))
    assert proc.returncode == 0, proc.stderr
    md = (out / "study_history.md").read_text()
    row = next(ln for ln in md.splitlines() if ln.startswith("| L5 |"))
    # sample std (ddof 1) of {1, 3} is sqrt(2); of {2, 4} too; of {0.2, 0.4} sqrt(0.02)
    assert "2.000 ± 1.414 (2)" in row and "3.000 ± 1.414 (2)" in row and "0.300 ± 0.141 (2)" in row
    assert "| no_encoder | 5.000 ± 0.000 (1) |" in md
    assert "`open_loop_events/grasp/rmse_norm`" in md and "rmse_norm/H1" not in md  # prefix match, no components
    assert "wall time: 40 s" in md  # 3 trainings of 10 s, 2 closed loops of 5 s and "budget: 50 training steps" in md
    assert "does not beat the no-encoder" not in md.split("open_loop/rmse_norm`: best")[1].split("\n")[0]
    assert (out / "study_history.png").stat().st_size > 1000


def test_aggregator_logs_page_table_and_figures_to_an_offline_wandb_run(tmp_path):
    study = tmp_path / "embed"
    for seed in (0, 1):
        _fake_run(study, f"E8_s{seed}", {"open_loop/rmse_norm": 1.0 + seed})
    proc = _script("aggregate", str(study), "--out-dir", str(tmp_path / "results"), "--wandb")
    assert proc.returncode == 0, proc.stderr
    run = next((study / "wandb").glob("offline-run-*"))
    media = {p.name.split("_")[0] for p in (run / "files" / "media").rglob("*") if p.is_file()}
    assert {"results", "study", "page"} <= media  # the table, the figure and the page
    record = next(run.glob("run-*.wandb")).read_bytes()  # the run's name and job type, as W&B will show them
    assert b"embed_results" in record and b"aggregate" in record


def test_aggregator_refuses_a_folder_that_is_not_a_study(tmp_path):
    (tmp_path / "sizes").mkdir()
    proc = _script("aggregate", str(tmp_path / "sizes"))
    assert proc.returncode != 0 and "sizes" in proc.stderr and "history" in proc.stderr


def test_dashboard_renders_learning_curves_from_csv_logs(tmp_path):
    study = tmp_path / "embed"
    for seed, loss in ((0, 1.0), (1, 2.0)):
        folder = _fake_run(study, f"E8_s{seed}", {"open_loop/rmse_norm": loss})
        (folder / "csv").mkdir()
        (folder / "csv" / "metrics.csv").write_text(
            "epoch,step,train/loss,val/rmse_norm\n0,24,%f,\n0,49,%f,\n0,49,,%f\n" % (loss, loss / 2, loss))
    from experiments.runs import csv_curves

    dash = _module("dashboard")
    assert csv_curves(study / "E8_s1" / "csv" / "metrics.csv") == {
        "train/loss": [(24, 2.0), (49, 1.0)], "val/rmse_norm": [(49, 2.0)]}
    png = dash.render(study, tmp_path / "dash.png")
    assert png.stat().st_size > 1000


def test_embedding_response_time_of_a_step_change():
    figures = _module("figures")
    t = figures.np.arange(0, 10, 0.01)
    r = figures.np.where(t[:, None] >= 5.0 + 0.3, 1.0, 0.0) * figures.np.ones((1, 4))
    r = r + 0.01 * figures.np.random.default_rng(0).standard_normal(r.shape)
    out = figures.response(t, r, 5.0)
    assert abs(out["t50_s"] - 0.3) < 0.02 and abs(out["t90_s"] - 0.3) < 0.02
    assert out["shift_over_spread"] > 50


@pytest.mark.slow
def test_figures_on_a_tiny_trained_checkpoint(tmp_path):
    """t-SNE, PCA and r_t figures from real (fast_dev_run) checkpoints on the suite's tiny data (~1 min)."""
    runs = {}
    for model in ("regime_diffusion", "diffusion"):
        runs[model] = tmp_path / model
        cli("train.py", f"model={model}", "debug=fdr", *TINY_DATA, f"hydra.run.dir={runs[model]}", root=tmp_path)
    out = tmp_path / "figs"  # the runs' .hydra/config.yaml name their dataset by its absolute data.root
    proc = _script("figures", "all", "--regime", str(runs["regime_diffusion"] / "predictor"),
                   "--plain", str(runs["diffusion"] / "predictor"), "--samples", "300", "--out-dir", str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("fig2_tsne", "fig4_pca", "embedding_rt"):
        assert (out / f"{name}.png").stat().st_size > 1000
        assert "commit" in (out / f"{name}.md").read_text()
    pca = json.loads((out / "fig4_pca.json").read_text())
    assert set(pca) == {"with regime", "without regime"} and all(v["rmse_norm"] > 0 for v in pca.values())
    emb = json.loads((out / "embedding_rt.json").read_text())
    assert isinstance(emb["flight"], int)
    proc = _script("figures", "embedding", "--regime", str(runs["diffusion"] / "predictor"), "--out-dir", str(out))
    assert proc.returncode != 0 and "no encoder" in proc.stderr


def test_metric_globs_pick_renamed_scores_but_not_components_or_h1_variants():
    readout = _module("readout")
    keys = ["open_loop/rmse_norm", "open_loop/rmse_norm/H1", "open_loop_events_post/rmse_norm",
            "open_loop_events_step1/rmse_norm", "open_loop_step1/rmse_norm", "open_loop_shift/rmse_norm",
            "closed_loop/p500_v1.0/rmse_mean", "closed_loop/p300_v0.5/rmse_mean"]
    assert readout.matching(keys, readout.PLOTTED) == [
        "open_loop/rmse_norm", "open_loop_events_post/rmse_norm", "open_loop_shift/rmse_norm",
        "closed_loop/p500_v1.0/rmse_mean"]
    assert readout.matching(keys, readout.TABLE_ONLY) == ["open_loop_step1/rmse_norm"]
    assert readout.mean_std([1.0, None, float("nan"), 3.0]) == (2.0, 2 ** 0.5, 2)


def test_steps_page_reports_latency_per_k_over_seeds(tmp_path):
    study = tmp_path / "steps"
    for seed, (ms, ddim) in enumerate(((10.0, 3.0), (14.0, 5.0))):
        folder = _fake_run(study, f"K20_s{seed}", {"open_loop/rmse_norm": 1.0 + seed})
        (folder / "open_loop_ddim5").mkdir()  # the same checkpoint drawn by DDIM-5: its keys do not clash
        (folder / "open_loop_ddim5" / "metrics.json").write_text(json.dumps({"open_loop/rmse_norm": 2.0 + 2 * seed}))
        (folder / "bench").mkdir()
        rows = [{"path": "eager", "sched": "ddpm", "batch": 1, "p50_ms": ms},
                {"path": "eager", "sched": "ddim", "batch": 1, "p50_ms": ddim},
                {"path": "eager", "sched": "ddpm", "batch": 10, "p50_ms": 99.0},
                {"path": "reference", "sched": "ddpm", "batch": 1, "p50_ms": 99.0}]
        (folder / "bench" / "latency.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    out = tmp_path / "results"
    proc = _script("aggregate", str(study), "--out-dir", str(out))
    assert proc.returncode == 0, proc.stderr
    md = (out / "study_steps.md").read_text()
    assert "| K20 | 12.000 ± 2.828 (2) | 1.500 ± 0.707 (2) | 4.000 ± 1.414 (2) | 3.000 ± 1.414 (2) |" in md
    assert (out / "study_steps_cost.png").stat().st_size > 1000


def test_runner_executes_each_step_once_in_parallel_then_links(tmp_path, monkeypatch):
    """The orchestration with the commands replaced: every canonical run's steps once, resumable, shared runs linked;
    a failed open loop leaves the run's other evaluations to run."""
    from experiments import orchestrator
    from experiments.plans import study as runner
    from fake_commands import write

    calls = []

    def fake(command, log):
        run, label = log.parent.name, log.stem  # steps log into <run>/<step>.log
        calls.append((run, label))
        log.parent.mkdir(parents=True, exist_ok=True)
        if run == "K50_s1" and label == "open_loop":
            return 1  # one failure: that step writes nothing
        if label == "train":
            (log.parent / "predictor").mkdir(exist_ok=True)
            write(log.parent / "predictor" / "config.json", "{}")
            write(log.parent / "metrics.json", json.dumps({"train/steps": 5}))
        elif label == "bench":
            (log.parent / "bench").mkdir(exist_ok=True)
            write(log.parent / "bench" / "latency.jsonl", "{}\n")
        else:
            (log.parent / label).mkdir(exist_ok=True)
            write(log.parent / label / "metrics.json", json.dumps({"closed_loop/trials": 1}))
        return 0

    monkeypatch.setattr(orchestrator, "execute", fake)
    argv = ["--study", "steps", "--seeds", "0", "1", "--steps", "5", "--trials", "1", "--root", str(tmp_path),
            "--jobs", "2", "--no-report"]
    assert runner.main(argv) == 1
    assert ("K50_s1", "closed_loop") in calls and ("K50_s1", "bench") in calls  # they need the training only
    assert sorted(c for c in calls if c[0] == "K5_s0") == [("K5_s0", s) for s in
                                                            ("bench", "closed_loop", "open_loop", "open_loop_ddim5",
                                                             "train")]
    assert len(calls) == len(set(calls))
    assert (tmp_path / "steps" / "K20_s0").resolve() == (tmp_path / "history" / "L10_s0").resolve()
    calls.clear()
    assert runner.main(argv) == 1
    assert calls == [("K50_s1", "open_loop")]  # only what was left
