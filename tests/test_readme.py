"""Every command the README shows must work: train/evaluate lines compose (as `--cfg job` would, sweeps expanded
job by job) and the training ones pass the checks that run before any work; every script it names exists."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser

from aermani.apps import CONF_DIR
from aermani.vehicle import arm_vehicle
from conftest import ROOT

ARM = arm_vehicle()

ENTRY = {"train.py": "train", "aermani-train": "train", "evaluate.py": "eval", "aermani-eval": "eval"}


def readme_commands() -> list[str]:
    """Shell lines of the README's ```bash blocks, comments stripped."""
    text = (ROOT / "README.md").read_text()
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            line = line.split(" #", 1)[0].strip()
            if line and not line.startswith("#"):
                lines.append(line)
    return lines


def hydra_commands() -> list[tuple[str, list[str], bool]]:
    """(config name, overrides, multirun) of each train/evaluate line."""
    out = []
    for line in readme_commands():
        words = shlex.split(line)
        hit = [i for i, w in enumerate(words) if w in ENTRY]
        if not hit:
            continue
        args = words[hit[0] + 1:]
        multirun = "-m" in args
        out.append((ENTRY[words[hit[0]]], [a for a in args if a != "-m"], multirun))
    return out


def test_readme_shows_train_and_evaluate_commands():
    kinds = {name for name, _, _ in hydra_commands()}
    assert kinds == {"train", "eval"}


def _jobs(overrides: list[str], multirun: bool) -> list[list[str]]:
    if not multirun:
        return [overrides]
    parsed = OverridesParser.create().parse_overrides(overrides)
    return [list(job) for batch in BasicSweeper.split_arguments(parsed, max_batch_size=None) for job in batch]


@pytest.mark.parametrize("config_name, overrides, multirun", hydra_commands(),
                         ids=lambda v: " ".join(v) if isinstance(v, list) else str(v))
def test_readme_command_composes(config_name, overrides, multirun):
    from omegaconf import OmegaConf

    from aermani.models.base import WindowSpec, build_model

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        for job in _jobs(overrides, multirun):
            cfg = compose(config_name=config_name, overrides=job)
            if config_name == "train":  # the model and window the line asks for build (train.py's first check)
                spec = WindowSpec.from_cfg(cfg.window, **ARM.window_dims())
                build_model(cfg.model.name, spec, **OmegaConf.to_container(cfg.model.config, resolve=True))


def test_readme_scripts_exist():
    """Each script a README command runs, by path or as a module of the experiments package (`-m experiments.x`)."""
    named = set()
    for line in readme_commands():
        words = shlex.split(line)
        named.update(w for w in words if re.fullmatch(r"[\w./-]+\.(py|sh)", w))
        named.update(m.replace(".", "/") + ".py" for flag, m in zip(words, words[1:])
                     if flag == "-m" and m.startswith("experiments."))
    assert named, "the README names no script"
    missing = sorted(p for p in named if not (ROOT / p).is_file())
    assert not missing, f"README names scripts that do not exist: {missing}"


def test_every_cited_document_is_in_the_repository():
    """Docstrings, configs, tests and docs cite docs/*.md, experiments/results/* and experiments/*.py: each resolves."""
    cited = re.compile(r"(?<![\w./])((?:docs|experiments)/[\w./-]*\w\.(?:md|py|sh|png))")
    sources = [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]
    for folder, pattern in (("src", "*.py"), ("conf", "*.yaml"), ("tests", "*.py"), ("experiments", "*.py")):
        sources += (ROOT / folder).rglob(pattern)
    missing = sorted({f"{src.relative_to(ROOT)}: {ref}" for src in sources for ref in cited.findall(src.read_text())
                      if "<" not in ref and not (ROOT / ref).exists()})
    assert not missing, f"cited but not in the repository: {missing}"
    code = [p for p in sources if p.suffix in (".py", ".yaml") and p.resolve() != Path(__file__).resolve()]
    assert not [p.name for p in code if "DESIGN.md" in p.read_text()], "the design notes are docs/design.md"


def test_every_cited_entry_of_a_document_exists():
    """Code cites a decision or a section by its title (`docs/decisions.md, "backend=auto"`): each names an entry's
    bold title or a heading of that document, backticks aside, so a renamed entry cannot leave a dead pointer."""
    cited = re.compile(r"(docs/[\w.-]+\.md),\s*(?:#\s*)?\"([^\"]+)\"")
    sources = [*(ROOT / "src").rglob("*.py"), *(ROOT / "conf").rglob("*.yaml"), *(ROOT / "experiments").rglob("*.py"),
               *(ROOT / "experiments").glob("*.sh")]
    refs = {(doc, " ".join(title.split())) for src in sources for doc, title in cited.findall(src.read_text())}
    assert ("docs/decisions.md", "backend=auto") in refs  # the pattern finds a citation that spans a comment's lines

    def titles(doc: str) -> list[str]:
        text = (ROOT / doc).read_text().replace("`", "")
        return re.findall(r"^- \*\*(.+?)\*\*", text, re.M) + re.findall(r"^#+ (.+)$", text, re.M)

    missing = sorted(f"{doc}: {title!r}" for doc, title in refs
                     if not any(t.startswith(title) for t in titles(doc)))
    assert not missing, f"cited entries that the documents lack: {missing}"


def _value_overrides(overrides: list[str]) -> list[tuple[str, str]]:
    """The `a.b=value` overrides of a line (not config groups, not paths the reader fills in)."""
    out = []
    for o in overrides:
        key, _, value = o.partition("=")
        if "." in key and not key.startswith(("hydra.", "+", "~")) and "," not in value and "<" not in value:
            out.append((key, value))
    return out


@pytest.mark.parametrize("config_name, overrides, multirun", hydra_commands(),
                         ids=lambda v: " ".join(v) if isinstance(v, list) else str(v))
def test_readme_examples_change_what_they_set(config_name, overrides, multirun):
    """An example option that only restates the default shows nothing (eval.predictor.clip_frames_std=4 did)."""
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        for job in _jobs(overrides, multirun):
            for key, _ in _value_overrides(job):
                without = compose(config_name=config_name, overrides=[o for o in job if not o.startswith(key + "=")])
                given = compose(config_name=config_name, overrides=job)
                assert OmegaConf.select(given, key) != OmegaConf.select(without, key), f"{key} is the default"


def _dashboards() -> str:
    text = (ROOT / "README.md").read_text()
    return " ".join(text.split("## Dashboards", 1)[1].split("\n## ", 1)[0].split())


def _logger_targets(config_name: str, overrides: list[str]) -> dict:
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=overrides)
    return {c["_target_"].rsplit(".", 1)[1]: c for c in (cfg.logger or {}).values() if c}


def test_readme_csv_claim_holds_for_every_logger_it_names():
    sentence = _dashboards().split("CSV logs are written by", 1)[1].split(". ", 1)[0]
    named = re.findall(r"`logger=(\w+)`", sentence)
    assert set(named) == {"default", "csv", "tensorboard"}
    for name in named:
        for config_name in ("train", "eval"):
            assert "CSVLogger" in _logger_targets(config_name, [f"logger={name}"]), (name, config_name)
    assert "TensorBoardLogger" in _logger_targets("train", ["logger=tensorboard"])
    assert set(_logger_targets("train", [])) == {"WandbLogger", "CSVLogger"}  # "training's default"
    assert set(_logger_targets("eval", [])) == {"CSVLogger"}  # "evaluation's default": CSV only


def test_readme_job_types_are_the_ones_runs_get():
    text = _dashboards()
    claim = text.split("`job_type` is", 1)[1].split(". ", 1)[0]
    assert re.findall(r"`(\w+)`", claim) == ["train", "open_loop", "closed_loop", "eval", "aggregate"]
    assert "log to W&B with `logger=default`, to CSV only by default" in claim
    assert _logger_targets("train", [])["WandbLogger"]["job_type"] == "train"
    for name in ("open_loop", "closed_loop"):
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="eval", overrides=[f"eval={name}", "logger=default"])
        assert cfg.logger.wandb.job_type == name
    study = (ROOT / "experiments" / "plans" / "study.py").read_text() + \
        (ROOT / "experiments" / "study" / "aggregate.py").read_text()
    assert '_wandb(r, "eval"' in study and 'job_type="aggregate"' in study


def test_readme_cpu_install_is_the_one_ci_sets_up():
    """The README's CPU install line and scripts/setup.sh (CI's set-up, which then checks that no CUDA package came)
    use the same index; the GPU line names a CUDA index."""
    lines = [x for x in readme_commands() if x.startswith("pip install torch")]
    indexes = [shlex.split(x)[shlex.split(x).index("--index-url") + 1] for x in lines]
    assert len(indexes) == 2 and indexes[0].endswith("/cpu") and re.search(r"/cu\d+$", indexes[1])
    setup = (ROOT / "scripts" / "setup.sh").read_text()
    assert f"TORCH_INDEX=${{TORCH_INDEX:-{indexes[0]}}}" in setup
    assert '--index-url "$TORCH_INDEX"' in setup and "torch.version.cuda is not None" in setup
