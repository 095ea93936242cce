"""End-to-end runs through the real command line (train.py, evaluate.py)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import torch
import yaml

from conftest import ROOT, TINY_DATA, cli, compose_config, conf_yaml

MODELS = ["regime_diffusion", "diffusion", "mlp", "gp", "gpt2", "sysid"]


@pytest.fixture(scope="module")
def zoo_run(cli_root):
    """One multirun over all six models with fast_dev_run: the smoke test every model goes through."""
    sweep = cli_root / "sweep"
    proc = cli("train.py", "-m", f"model={','.join(MODELS)}", "debug=fdr", *TINY_DATA, f"hydra.sweep.dir={sweep}",
               "hydra.sweep.subdir=${model.name}", root=cli_root)
    return sweep, proc


@pytest.fixture(scope="module")
def zoo_sweep(zoo_run) -> Path:
    return zoo_run[0]


def test_multirun_tables_its_jobs_and_prints_where(zoo_run):
    sweep, proc = zoo_run
    assert f"sweep summary: {sweep / 'summary.md'}" in proc.stdout
    # the closed-form fit (sysid) says nothing of an optimizer it has no use for, and no bar reads 0.00it/s
    assert "configure_optimizers" not in proc.stdout + proc.stderr and "it/s" not in proc.stdout + proc.stderr
    import csv

    with open(sweep / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["job"] for r in rows] == [str(i) for i in range(len(MODELS))]
    assert [r["folder"] for r in rows] == MODELS
    assert [r["overrides"].split()[0] for r in rows] == [f"model={m}" for m in MODELS]
    for r in rows:
        metrics = json.loads((sweep / r["folder"] / "metrics.json").read_text())
        assert float(r["val/rmse_norm"]) == pytest.approx(metrics["val/rmse_norm"])
        assert int(r["train/steps"]) == metrics["train/steps"]
    md = (sweep / "summary.md").read_text().splitlines()
    assert md[2].startswith("| job | folder | overrides | val/rmse_norm |") and len(md) == 4 + len(MODELS)


@pytest.mark.parametrize("model", MODELS)
def test_sweep_job_writes_metrics_and_predictor(zoo_sweep, model):
    job = zoo_sweep / model
    metrics = json.loads((job / "metrics.json").read_text())
    assert metrics["model/params"] > 0
    assert 0 < metrics["val/rmse_norm"] < 100
    assert all(f"val/rmse_norm/H{i}" in metrics for i in range(1, 9))
    assert (job / ".hydra" / "config.yaml").is_file()
    from aermani.runtime.artifact import load_artifact

    art = load_artifact(job / "predictor")
    assert art.model_name == model and art.spec.history == 10


def conf_model(name: str) -> dict:
    """conf/model/<name>.yaml as train.py composes it (its module options and config dataclass's defaults)."""
    return conf_yaml(f"model/{name}.yaml")


@pytest.mark.parametrize("model", MODELS)
def test_open_loop_eval_of_each_fast_dev_run_checkpoint(zoo_sweep, cli_root, model):
    """evaluate.py's job in-process (the CLI itself is exercised below), on every model's fast_dev_run."""
    from aermani.eval.evaluate import evaluate

    out = cli_root / f"eval_{model}"
    cfg = compose_config("eval", ["eval=open_loop", f"ckpt_path={zoo_sweep / model / 'predictor'}", *TINY_DATA,
                            f"data.root={cli_root}/datasets", "eval.n_samples=4", f"paths.output_dir={out}",
                            "logger=none"])
    metrics = evaluate(cfg)
    written = json.loads((out / "metrics.json").read_text())
    assert written["open_loop/rmse_norm"] == pytest.approx(metrics["open_loop/rmse_norm"])
    assert metrics["open_loop/rmse_norm"] > 0
    assert "| " + model in (out / "table.md").read_text()
    assert (out / "h_vs_hat.png").stat().st_size > 0
    assert ("open_loop/crps" in metrics) == (model in ("regime_diffusion", "diffusion", "gp"))


def test_open_loop_scores_the_same_checkpoint_with_another_sampler(zoo_sweep, cli_root):
    from aermani.eval.evaluate import evaluate

    scores = {}
    for name, sampler in (("ddpm", []), ("ddim5", ["predictor.inference=ddim", "predictor.inference_steps=5"])):
        cfg = compose_config("eval", ["eval=open_loop", f"ckpt_path={zoo_sweep / 'diffusion' / 'predictor'}",
                                      *TINY_DATA, f"data.root={cli_root}/datasets", "eval.n_samples=2",
                                      "eval.point_samples=2", "eval.benchmark=false", "eval.plots=false",
                                      f"paths.output_dir={cli_root / ('sampler_' + name)}", "logger=none", *sampler])
        scores[name] = evaluate(cfg)["open_loop/rmse_norm"]
    assert scores["ddim5"] > 0 and scores["ddim5"] != scores["ddpm"]
    bad = compose_config("eval", ["eval=open_loop", f"ckpt_path={zoo_sweep / 'mlp' / 'predictor'}",
                                  "predictor.inference=ddim", "logger=none", f"paths.output_dir={cli_root / 'bad'}"])
    with pytest.raises(Exception, match="diffusion-only"):
        evaluate(bad)


def test_closed_loop_cli_flies_a_checkpoint_and_the_controller_alone(zoo_sweep, cli_root):
    short = ["eval=closed_loop", "eval.trials=1", "eval.payloads_g=[300]", "eval.speeds=[1.0]", "eval.workers=1",
             "eval.plots=false", "mission.return_and_land=false", "logger=csv"]
    for name, ckpt in (("none", "model=none"), ("mlp", f"ckpt_path={zoo_sweep / 'mlp' / 'predictor'}")):
        out = cli_root / f"closed_{name}"
        cli("evaluate.py", ckpt, *short, f"hydra.run.dir={out}", root=cli_root)
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["closed_loop/trials"] == 1
        assert "300 g, 1 m/s" in (out / "table.md").read_text()
        if name == "none":  # the controller alone flies this cell (measured 0.157 m over 10 trials)
            assert metrics["closed_loop/failures"] == 0 and metrics["closed_loop/p300_v1.0/rmse_mean"] < 0.4
        else:  # an untrained model may fail, but the run ends and counts it
            assert metrics["closed_loop/p300_v1.0/failures"] in (0, 1)


def test_a_default_run_prints_a_few_useful_lines_and_its_true_rate_off_a_terminal(cli_root, monkeypatch):
    monkeypatch.setenv("AERMANI_PROGRESS_S", "2")  # progress lines every 2 s instead of 30, to read the rate
    run = cli_root / "quiet"
    proc = cli("train.py", "trainer.max_steps=150", "trainer.val_check_interval=50", *TINY_DATA,
               f"hydra.run.dir={run}", root=cli_root)
    lines = (proc.stdout + proc.stderr).splitlines()
    stamp = r"^\[\d{4}-\d\d-\d\d (\d\d):(\d\d):(\d\d),(\d{3})\]"
    pattern = re.compile(stamp + r"\[aermani.progress\]\[INFO\] - training (\d+)/150 steps \(\d+%\) \| ([\d.]+) "
                         r"steps/s \| elapsed (\d+):(\d\d):(\d\d) \| eta [\d:?]+ \| val/rmse_norm [\d.]+$")
    progress = [m.groups() for m in map(pattern.match, lines) if m]
    others = [x for x in lines if "[aermani.progress]" not in x]
    tasks = {x.split(" - ", 1)[1].split(" ")[0] for x in lines if "[aermani.progress]" in x}
    # at the default 30 s a run this short prints one progress line per task (data generation unless the tiny set
    # is cached already, training): its last
    assert "training" in tasks <= {"flights", "training"} and len(others) + len(tasks) <= 12, "\n".join(others)
    assert not any(x.startswith("wandb:") or "pybullet build time" in x or len(x) > 400 for x in others), others
    assert sum(x.count("wandb sync ") for x in others) == 1 and not any("metrics: {" in x for x in others)
    assert any(re.search(r"val/rmse_norm +[\d.]+ \(150 steps, [\d.]+ s\)$", x) for x in others)
    assert len(progress) >= 2 and int(progress[-1][4]) == 150  # 150 steps over several epochs of the tiny set
    clock = [3600 * int(h) + 60 * int(m) + int(sec) + int(ms) / 1000 for h, m, sec, ms, *_ in progress]
    elapsed = [3600 * int(h) + 60 * int(m) + int(sec) for *_, h, m, sec in progress]
    for i, (_, _, _, _, step, rate, *_) in enumerate(progress):
        # the rate is steps over this process's training time, within the 1 s rounding of the elapsed field
        assert abs(float(rate) * elapsed[i] - int(step)) <= float(rate) * 0.5 + 1
        # the elapsed field keeps the log's wall clock (an epoch does not restart it)
        assert abs((elapsed[i] - elapsed[0]) - (clock[i] - clock[0])) <= 1.5
    assert elapsed[-1] <= json.loads((run / "metrics.json").read_text())["train/wall_s"] + 1
    # the learning curves as a picture, and as media in the W&B run
    assert (run / "learning_curves.png").stat().st_size > 0
    assert list(run.glob("wandb/offline-run-*/files/media/images/figures/learning_curves_*.png"))


@pytest.mark.slow
def test_single_machine_cpu_ddp_config_trains_on_two_processes(cli_root):
    run = cli_root / "ddp_cpu"
    proc = cli("train.py", "trainer=ddp_cpu", "model=mlp", "trainer.max_steps=6", "trainer.val_check_interval=3",
               *TINY_DATA, f"hydra.run.dir={run}", root=cli_root)
    out = proc.stdout + proc.stderr
    assert "MEMBER: 1/2" in out and "MEMBER: 2/2" in out and "distributed_backend=gloo" in out
    assert json.loads((run / "metrics.json").read_text())["train/steps"] == 6
    assert out.count("training 6/6 steps") == 1  # rank 0 alone reports progress
    assert (run / "predictor" / "model.safetensors").is_file()


def test_resume_continues_global_step(cli_root):
    run = cli_root / "resume"
    common = ["model=mlp", "logger=csv", *TINY_DATA, f"hydra.run.dir={run}", "trainer.val_check_interval=3",
              "trainer.limit_val_batches=1"]
    cli("train.py", "trainer.max_steps=6", *common, root=cli_root)
    assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 6
    first_wall = json.loads((run / "metrics.json").read_text())["train/wall_s"]
    second = cli("train.py", "trainer.max_steps=9", *common, root=cli_root)
    assert "resuming from" in second.stdout + second.stderr
    # The console: Lightning's lines once (Hydra's format, not its own "INFO: ..." copy), no advertising tip.
    assert second.stdout.count("GPU available:") == 1 and "GPU available:" not in second.stderr
    assert "`Trainer.fit` stopped" not in second.stdout + second.stderr  # the progress line's last step says it
    assert "Tip:" not in second.stdout + second.stderr and "resuming from a checkpoint that ended" not in second.stderr
    assert re.search(rf"^  run folder +{re.escape(str(run))}$", second.stdout, re.MULTILINE)  # the summary block
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["train/steps"] == 9 and metrics["train/wall_s"] > first_wall  # the time of both parts
    # Lightning's CSVLogger deletes the metrics.csv it finds; the first part of the curve is kept beside it.
    from experiments.runs import run_curves

    assert sorted((run / "csv").glob("metrics*.csv")) == [run / "csv" / "metrics.0.csv", run / "csv" / "metrics.csv"]
    val_steps = [s for s, _ in run_curves(run)["val/rmse_norm"]]
    assert min(val_steps) < 6 < max(val_steps) and val_steps == sorted(set(val_steps))
    from aermani.runtime.artifact import load_artifact

    assert load_artifact(run / "checkpoints" / "last.ckpt").meta["trained_steps"] == 9


def test_step_metrics_logged_only_when_a_logger_writes_them_give_the_same_csv(cli_root, monkeypatch):
    """training_step skips self.log on the steps whose values no logger receives; the CSV a run writes is the one
    it wrote when every step logged (same seed, same steps, same values)."""
    from aermani.training.module import ResidualLitModule
    from aermani.training.run import train

    def run(name):
        out = cli_root / name
        cfg = compose_config("train", ["model=diffusion", "logger=csv", *TINY_DATA, f"data.root={cli_root}/datasets",
                                       f"paths.output_dir={out}", "trainer.max_steps=12",
                                       "trainer.log_every_n_steps=5", "trainer.val_check_interval=6",
                                       "callbacks=none"])
        train(cfg)
        return (out / "csv" / "metrics.csv").read_text()

    gated = run("log_gated")
    monkeypatch.setattr(ResidualLitModule, "_loggers_write_this_step", lambda self: True)
    assert run("log_every_step") == gated
    steps = {int(line.split(",")[1]) for line in gated.splitlines()[1:] if line.split(",")[2]}
    assert {4, 9} <= steps  # the train/loss rows at every 5th step are there


def test_last_checkpoint_is_the_newest_even_without_improvement(cli_root):
    """With lr = 0 (and no spectral-norm power iteration, which moves the weights even then) the validation score
    never improves after the first check; last.ckpt must still hold the final step (Lightning's save_last on the
    monitored callback leaves it at step 3, and a resumed run would repeat steps 4-6)."""
    run = cli_root / "no_improvement"
    cli("train.py", "model=mlp", "logger=csv", *TINY_DATA, f"hydra.run.dir={run}", "trainer.max_steps=6",
        "trainer.val_check_interval=3", "trainer.limit_val_batches=1", "model.optimizer.lr=0.0",
        "model.config.spectral_norm=false", root=cli_root)
    assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 6
    assert torch.load(run / "checkpoints" / "best.ckpt", weights_only=False)["global_step"] == 3


@pytest.mark.parametrize(
    "override, message",
    [
        ("window.history=0", "L=0"),
        ("model.config.num_train_timesteps=0", "K"),
        ("model.config.embed_dim=0", "embed_dim"),
        ("window.horizon=5", "S=5"),
        ("data.batch_size=0", "batch_size"),
        ("data.source=rosbag", "rosbag"),
    ],
)
def test_bad_input_fails_before_any_work(tmp_path, override, message):
    from aermani.training.run import train

    cfg = compose_config("train", [override, "logger=none", f"data.root={tmp_path}/datasets",
                             f"paths.output_dir={tmp_path}/run"])
    with pytest.raises(ValueError, match=message):
        train(cfg)
    assert not (tmp_path / "datasets").exists()  # nothing was generated


def test_unknown_model_lists_the_options(cli_root):
    proc = cli("train.py", "model=transformerx", root=cli_root / "bad", check=False)
    assert proc.returncode != 0
    assert "regime_diffusion" in proc.stdout + proc.stderr and "transformerx" in proc.stdout + proc.stderr


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The package as a user gets it: a wheel built from this checkout, installed into a folder of its own."""
    import subprocess
    import sys

    import shutil

    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "checkout"  # a copy: setuptools writes build/ into the tree it builds
    for name in ("src", "conf"):
        shutil.copytree(ROOT / name, src / name, symlinks=True, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md"):
        shutil.copy(ROOT / name, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(tmp / "dist")], check=True, capture_output=True, timeout=300)
    wheel = next((tmp / "dist").glob("aermani-*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q", "--target",
                    str(tmp / "site"), str(wheel)], check=True, capture_output=True, timeout=300)
    return tmp / "site"


def _installed_run(site: Path, command: str, *args: str, cwd: Path):
    import os
    import subprocess

    env = {**os.environ, "PYTHONPATH": str(site), "AERMANI_ROOT": str(cwd), "HYDRA_FULL_ERROR": "0"}
    return subprocess.run([str(site / "bin" / command), *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


def test_installed_wheel_composes_train_and_eval_from_its_own_configs(installed, tmp_path):
    (tmp_path / "mine" / "model").mkdir(parents=True)
    (tmp_path / "mine" / "model" / "tiny_mlp.yaml").write_text("defaults:\n  - mlp\n  - _self_\nname: tiny_mlp\n")
    train = _installed_run(installed, "aermani-train", "--config-dir", str(tmp_path / "mine"), "model=tiny_mlp",
                           "window.history=4", "--cfg", "job", cwd=tmp_path)
    assert train.returncode == 0, train.stderr
    cfg = yaml.safe_load(train.stdout)
    assert cfg["model"]["name"] == "tiny_mlp" and cfg["model"]["config"] == conf_model("mlp")["config"]
    assert cfg["window"] == {"history": 4, "horizon": 8} and cfg["data"]["source"] == "sim"
    ev = _installed_run(installed, "aermani-eval", "model=none", "eval=closed_loop", "--cfg", "job", cwd=tmp_path)
    assert ev.returncode == 0, ev.stderr
    assert yaml.safe_load(ev.stdout)["eval"]["name"] == "closed_loop"
    sources = sorted(p.relative_to(ROOT / "src").as_posix() for p in (ROOT / "src").rglob("*.cpp"))
    assert sources and [s for s in sources if not (installed / s).is_file()] == []  # the C++ the kernels build from
    shipped = sorted(p.relative_to(ROOT / "conf") for p in (ROOT / "conf").rglob("*.yaml"))
    wheel_conf = installed / "aermani" / "conf"
    copied = sorted(p.relative_to(wheel_conf) for p in wheel_conf.rglob("*") if p.is_file())
    assert copied == shipped  # every config, nested groups too, and nothing else (setup.py's build step)
    assert all((wheel_conf / p).read_bytes() == (ROOT / "conf" / p).read_bytes() for p in shipped)
    where = _installed_run(installed, "aermani-train", "--info", "searchpath", cwd=tmp_path)
    assert str(installed / "aermani" / "conf") in where.stdout and str(ROOT / "conf") not in where.stdout


def test_the_package_holds_no_link_and_a_checkout_reads_the_top_level_conf():
    """src/ has no symlink (they break on some clones and filesystems); a checkout's configs are conf/ itself."""
    from aermani.config_files import CONF_DIR

    assert [p for p in (ROOT / "src").rglob("*") if p.is_symlink()] == []
    assert CONF_DIR == ROOT / "conf"


def test_the_repository_tracks_no_link():
    """A committed link (a worktree's .venv pointing at a shared one) replaces the real folder of every checkout that
    merges it, so none is tracked: git's mode 120000 is a link."""
    import shutil
    import subprocess

    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    listed = subprocess.run(["git", "ls-files", "-s"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert listed and [line.split("\t", 1)[1] for line in listed.splitlines() if line.startswith("120000")] == []


def test_the_configs_are_found_in_the_package_first_and_their_absence_names_each_place(tmp_path):
    from aermani.config_files import find_conf_dir

    wheel, checkout = tmp_path / "site" / "aermani" / "conf", tmp_path / "conf"
    for folder in (wheel, checkout):
        folder.mkdir(parents=True)
        (folder / "train.yaml").write_text("seed: 0\n")
    assert find_conf_dir((wheel, checkout)) == wheel
    (wheel / "train.yaml").unlink()
    assert find_conf_dir((wheel, checkout)) == checkout
    (checkout / "train.yaml").unlink()
    with pytest.raises(FileNotFoundError, match=f"no train.yaml in {wheel} or {checkout}; reinstall"):
        find_conf_dir((wheel, checkout))


def test_installed_commands_take_a_users_config_dir(installed, tmp_path):
    """A user's own folder (-cd, relative to where they run) adds a model option that changes a shipped model's
    setting, an experiment that selects it, and a mission; their values reach the composed job. A file named like a
    shipped one (Hydra would read the shipped one first) is refused in one line, by aermani-generate too."""
    mine = tmp_path / "mine"
    files = {
        "model/mlp_small.yaml": "defaults:\n  - mlp\n  - _self_\nname: mlp_small\nconfig:\n  hidden: [32, 32]\n",
        "experiment/quick.yaml": "# @package _global_\ndefaults:\n  - override /model: mlp_small\n  - _self_\n"
                                 "seed: 7\ntrainer:\n  max_steps: 11\n",
        "mission/late_drop.yaml": "defaults:\n  - pick_place\n  - _self_\nrelease_at: 0.25\n",
    }
    for name, text in files.items():
        (mine / name).parent.mkdir(parents=True, exist_ok=True)
        (mine / name).write_text(text)
    train = _installed_run(installed, "aermani-train", "-cd", "mine", "experiment=quick", "--cfg", "job", cwd=tmp_path)
    assert train.returncode == 0, train.stderr
    cfg = yaml.safe_load(train.stdout)
    assert cfg["model"]["name"] == "mlp_small" and cfg["model"]["config"] == {**conf_model("mlp")["config"],
                                                                               "hidden": [32, 32]}
    assert cfg["seed"] == 7 and cfg["trainer"]["max_steps"] == 11
    ev = _installed_run(installed, "aermani-eval", "--config-dir", str(mine), "eval=closed_loop", "model=none",
                        "mission=late_drop", "--cfg", "job", cwd=tmp_path)
    assert ev.returncode == 0, ev.stderr
    mission = yaml.safe_load(ev.stdout)["mission"]
    assert mission == {**conf_yaml("mission/pick_place.yaml"), "release_at": 0.25}

    (mine / "model" / "mlp.yaml").write_text("name: mlp\nconfig:\n  lipschitz: 2.0\n")
    for command in ("aermani-train", "aermani-generate"):
        shadowed = _installed_run(installed, command, "--config-dir", "mine", "model=mlp", cwd=tmp_path)
        lines = [ln for ln in shadowed.stderr.splitlines() if ln.strip()]
        assert shadowed.returncode == 2 and len(lines) == 1, shadowed.stderr
        assert lines[0].startswith("error: ") and "model/mlp.yaml" in lines[0] and "new name" in lines[0]
    assert not (tmp_path / "outputs" / "datasets").exists()  # refused before any work


@pytest.mark.parametrize("experiment", ["ablation_embed", "ablation_history", "ablation_steps"])
def test_a_sweep_experiment_refuses_a_single_run(cli_root, experiment):
    proc = cli("train.py", f"experiment={experiment}", root=cli_root / "refused", check=False)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert lines[-1].startswith("error: this config sweeps ") and lines[-1].endswith("with -m")
    assert not (cli_root / "refused" / "datasets").exists()  # refused before any data was generated
