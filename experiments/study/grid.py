"""What the study trains: the ablated quantities, their values, the zero point, and where each run lives.

The grids (values and seeds) are the ablation experiments' (conf/experiment/ablation_*.yaml, the sweeps that
``train.py -m experiment=ablation_*`` runs); the paper's point is the shipped defaults (window and model schemas).
A setting is one point of a curve: ``L10`` (window.history=10), ``K20`` (num_train_timesteps=20), ``E32``
(embed_dim=32), ``no_encoder`` (the unconditioned ``diffusion`` model at the paper's L and K, the zero point of
every curve) or ``asmc`` (no model: the controller alone, flown closed loop only). Every regime run passes all three
quantities explicitly, so two settings with the same numbers are the same training job: the paper's point (L=10,
K=20, E=32) appears in all three studies and the zero point in each, and is trained once, in the first study of
STUDIES' order that has it; the other studies' folders link to that run.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import yaml

from aermani.models.diffusion_config import RegimeDiffusionConfig
from aermani.models.window import WindowConfig

from .. import ROOT

EXPERIMENTS = ROOT / "conf" / "experiment"
# the paper's choice (Implementation section): the defaults train.py trains with
PAPER = {"L": WindowConfig.history, "K": RegimeDiffusionConfig.num_train_timesteps,
         "E": RegimeDiffusionConfig.embed_dim}
ZERO = "no_encoder"
ASMC = "asmc"


@dataclass(frozen=True)
class Resampled:
    """An open-loop scoring of the same checkpoint drawn by another sampler: its folder under the run, the prefix
    its metric keys get when read (readout.load_run), and the evaluate.py overrides that choose the sampler."""
    folder: str
    prefix: str
    overrides: tuple


# The K study also scores each checkpoint drawn by DDIM with 5 steps, beside the latency bench_inference measures
# for the same sampler.
DDIM5 = Resampled("open_loop_ddim5", "ddim5/", ("predictor.inference=ddim", "predictor.inference_steps=5"))


@dataclass(frozen=True)
class Study:
    name: str
    symbol: str          # setting prefix and the PAPER key
    label: str           # x-axis label
    override: str        # the swept key of its experiment (conf/experiment/ablation_<name>.yaml)

    @cached_property
    def sweep(self) -> dict:
        """The experiment's sweep, key -> its values as strings."""
        text = (EXPERIMENTS / f"ablation_{self.name}.yaml").read_text()
        params = yaml.safe_load(text)["hydra"]["sweeper"]["params"]
        return {k: [v.strip() for v in str(vs).split(",")] for k, vs in params.items()}

    @property
    def values(self) -> tuple:
        return tuple(int(v) for v in self.sweep[self.override])

    @property
    def seeds(self) -> tuple:
        return tuple(int(v) for v in self.sweep["seed"])


STUDIES = {
    "history": Study("history", "L", "history length L [frames]", "window.history"),
    "steps": Study("steps", "K", "diffusion steps K", "model.config.num_train_timesteps"),
    "embed": Study("embed", "E", "regime embedding size", "model.config.embed_dim"),
}


@dataclass(frozen=True)
class Run:
    study: str
    setting: str         # "L10", "K20", "E32" or ZERO
    seed: int
    model: str
    L: int
    K: int
    E: int | None        # None: the model has no encoder

    @property
    def name(self) -> str:
        return f"{self.setting}_s{self.seed}"

    @property
    def identity(self) -> tuple:
        return self.model, self.L, self.K, self.E, self.seed

    def folder(self, root: Path) -> Path:
        return Path(root) / self.study / self.name

    def train_overrides(self) -> list[str]:
        value = {"L": self.L, "K": self.K, "E": self.E}
        return [f"model={self.model}", f"seed={self.seed}",
                *(f"{s.override}={value[s.symbol]}" for s in STUDIES.values() if value[s.symbol] is not None)]


def setting_runs(study: Study, seed: int) -> list[Run]:
    runs = []
    for v in study.values:
        q = {**PAPER, study.symbol: int(v)}
        runs.append(Run(study.name, f"{study.symbol}{v}", seed, "regime_diffusion", q["L"], q["K"], q["E"]))
    runs.append(Run(study.name, ZERO, seed, "diffusion", PAPER["L"], PAPER["K"], None))
    # the controller alone (model=none): Table II's floor, flown with the same trial seeds
    runs.append(Run(study.name, ASMC, seed, "none", 0, 0, None))
    return runs


def planned(studies: list[str], seeds: list[int]) -> list[Run]:
    """Every run of the chosen studies, settings outer, seeds inner, in STUDIES' order."""
    return [r for s in STUDIES.values() if s.name in studies for seed in seeds for r in setting_runs(s, seed)]


def canonical(run: Run) -> Run:
    """The run that trains this one's job: its first occurrence over all studies (fixed order, whatever is run now),
    so a later `--study steps` finds what `--study history` already trained."""
    for r in planned(list(STUDIES), [run.seed]):
        if r.identity == run.identity:
            return r
    return run


_SETTING = re.compile(r"^(?P<setting>[A-Za-z_]+?(?P<value>\d+)?)_s(?P<seed>\d+)$")


def parse_folder(name: str) -> tuple[str, int | None, int] | None:
    """'L10_s2' -> ('L10', 10, 2); 'no_encoder_s0' -> ('no_encoder', None, 0); anything else -> None."""
    m = _SETTING.match(name)
    if not m:
        return None
    value = m.group("value")
    return m.group("setting"), (int(value) if value is not None else None), int(m.group("seed"))

