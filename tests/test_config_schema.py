"""Each config file equals its dataclass's defaults, key by key: one source of truth per setting.

``assert_yaml_matches_dataclass`` is generic: add a row to SCHEMAS for a new (conf file, dataclass) pair."""

from __future__ import annotations

import dataclasses

import pytest

from aermani.control.asmc import ASMCConfig
from aermani.control.mission import MissionConfig
from aermani.data.config import DataConfig
from aermani.eval.closed_loop import ClosedLoopConfig
from aermani.models.base import WindowSpec
from aermani.sim.params import SimParams
from conftest import ROOT, conf_yaml

# (conf file, dataclass, YAML keys that are Hydra's only, dataclass fields the caller fills from other groups)
SCHEMAS = [
    ("eval/closed_loop.yaml", ClosedLoopConfig, {"name"}, {"controller", "mission", "sim"}),
    ("controller/asmc.yaml", ASMCConfig, set(), set()),
    ("mission/pick_place.yaml", MissionConfig, set(), set()),
    # data.sim is the sim group (${sim}); path, validation_path are data/csv.yaml's; benchmark_flights is written by
    # data/benchmark.py, never configured
    ("data/sim.yaml", DataConfig, {"sim"}, {"sim", "path", "validation_path", "benchmark_flights"}),
    ("sim/default.yaml", SimParams, set(), set()),
    ("window/default.yaml", WindowSpec, set(), {"frame_dim", "h_dim"}),  # fixed by the data schema
]


def dataclass_defaults(cls) -> dict:
    """The declared defaults of ``cls`` (not of an instance, whose __post_init__ may fill values), nested
    dataclasses as dicts."""
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            v = f.default
        elif f.default_factory is not dataclasses.MISSING:
            v = f.default_factory()
        else:
            continue
        out[f.name] = _as_yaml(dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v)
    return out


def _as_yaml(v):
    """Tuples as the lists YAML writes."""
    if isinstance(v, dict):
        return {k: _as_yaml(x) for k, x in v.items()}
    return [_as_yaml(x) for x in v] if isinstance(v, (list, tuple)) else v


def yaml_vs_dataclass(yaml_dict: dict, cls, hydra_only=(), filled_elsewhere=()) -> list[str]:
    """The disagreements between a config file and its dataclass's defaults, one line each (empty: equal)."""
    y = {k: v for k, v in yaml_dict.items() if k not in set(hydra_only)}
    d = {k: v for k, v in dataclass_defaults(cls).items() if k not in set(filled_elsewhere)}
    issues = [f"{k}: in the YAML, not a field of {cls.__name__}" for k in sorted(set(y) - set(d))]
    issues += [f"{k}: a field of {cls.__name__} missing from the YAML" for k in sorted(set(d) - set(y))]
    issues += [f"{k}: YAML {y[k]!r} != dataclass {d[k]!r}" for k in sorted(set(y) & set(d)) if y[k] != d[k]]
    return issues


def assert_yaml_matches_dataclass(path: str, cls, hydra_only=(), filled_elsewhere=()) -> None:
    issues = yaml_vs_dataclass(conf_yaml(path), cls, hydra_only, filled_elsewhere)
    assert not issues, f"conf/{path} vs {cls.__name__}:\n" + "\n".join(issues)


@pytest.mark.parametrize("path,cls,hydra_only,elsewhere", SCHEMAS, ids=[s[0] for s in SCHEMAS])
def test_yaml_equals_dataclass_defaults(path, cls, hydra_only, elsewhere):
    assert_yaml_matches_dataclass(path, cls, hydra_only, elsewhere)


def test_the_check_sees_a_difference():
    y = conf_yaml("controller/asmc.yaml")
    assert yaml_vs_dataclass({**y, "nu": 3.0}, ASMCConfig) == ["nu: YAML 3.0 != dataclass 2.0"]
    assert yaml_vs_dataclass({**y, "bogus": 1}, ASMCConfig) == ["bogus: in the YAML, not a field of ASMCConfig"]
    y.pop("robust")
    assert yaml_vs_dataclass(y, ASMCConfig) == ["robust: a field of ASMCConfig missing from the YAML"]


@pytest.mark.parametrize("group,cls", [("mission", MissionConfig), ("controller", ASMCConfig)])
def test_every_option_of_a_group_builds_its_dataclass(group, cls):
    """Options that extend the base file (mission=circle, controller=asmc_integral) hold only known keys."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    options = sorted(p.stem for p in (ROOT / "conf" / group).glob("*.yaml"))
    assert len(options) >= 2
    with initialize_config_dir(str(ROOT / "conf"), version_base=None):
        for name in options:
            node = OmegaConf.to_container(compose("eval", overrides=[f"{group}={name}"])[group], resolve=True)
            cls.from_dict(node)
