"""Each config file equals its dataclass's defaults, key by key: one source of truth per setting.

``assert_yaml_matches_dataclass`` is generic: add a row to SCHEMAS for a new (conf file, dataclass) pair."""

from __future__ import annotations

import dataclasses
import inspect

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
    # data.sim and data.vehicle are the sim and vehicle groups (${sim}, ${vehicle}); path, validation_path are
    # data/csv.yaml's, split data/nanobench.yaml's; benchmark_flights is written by data/benchmark.py, never configured
    ("data/sim.yaml", DataConfig, {"sim", "vehicle"}, {"sim", "vehicle", "path", "validation_path", "split",
                                                     "benchmark_flights"}),
    ("sim/default.yaml", SimParams, set(), set()),
    ("window/default.yaml", WindowSpec, set(), {"frame_dim", "h_dim", "extra_dim"}),  # the data config's widths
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


# -- model groups: conf/model/<name>.yaml against the model class and the training module ---------------------------
MODEL_OPTIONS = sorted(p.stem for p in (ROOT / "conf" / "model").glob("*.yaml") if p.stem != "none")


def composed_model(name: str | None = None) -> dict:
    """The model node as `train.py [model=<name>]` composes it (regime_diffusion's inherited keys included)."""
    from omegaconf import OmegaConf

    from conftest import compose_config

    return OmegaConf.to_container(compose_config("train", [f"model={name}"] if name else []).model, resolve=True)


def keyword_parameters(cls, stop=object, skip=("self", "spec")) -> dict:
    """name -> declared default (inspect.Parameter.empty: required) of ``cls.__init__`` and of every __init__ it
    forwards ``**kwargs`` to, up to ``stop``; a subclass's default wins."""
    params = {}
    for klass in cls.__mro__:
        if klass is stop:
            break
        if "__init__" not in vars(klass):
            continue
        sig = inspect.signature(vars(klass)["__init__"])
        for p in sig.parameters.values():
            if p.name not in skip and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
                params.setdefault(p.name, p.default)
        if not any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
            break
    return params


def yaml_vs_parameters(yaml_dict: dict, params: dict, owner: str) -> list[str]:
    """The disagreements between a YAML node and a constructor's keyword parameters, one line each (empty: equal):
    every key a parameter, every parameter in the YAML, every declared default equal to the YAML's value."""
    issues = [f"{k}: in the YAML, not a parameter of {owner}" for k in sorted(set(yaml_dict) - set(params))]
    for k in sorted(set(params) - set(yaml_dict)):
        required = params[k] is inspect.Parameter.empty
        issues.append(f"{k}: {'a required' if required else 'a'} parameter of {owner} missing from the YAML")
    issues += [f"{k}: YAML {yaml_dict[k]!r} != {owner} default {_as_yaml(params[k])!r}"
               for k in sorted(set(yaml_dict) & set(params))
               if params[k] is not inspect.Parameter.empty and _as_yaml(params[k]) != yaml_dict[k]]
    return issues


def test_every_model_option_is_a_registered_model():
    from aermani.models.base import MODEL_REGISTRY

    assert MODEL_OPTIONS == sorted(MODEL_REGISTRY)
    assert all(composed_model(name)["name"] == name for name in MODEL_OPTIONS)


@pytest.mark.parametrize("name", MODEL_OPTIONS)
def test_model_config_equals_the_constructor_defaults(name):
    """conf/model/<name>.yaml `config` and the model class's keyword parameters: the same keys, the same values, so
    `build_model(name, spec)` in Python is `train.py model=<name>`."""
    from aermani.models.base import ResidualModel, model_class

    cls = model_class(name)
    issues = yaml_vs_parameters(composed_model(name)["config"], keyword_parameters(cls, ResidualModel),
                                cls.__name__)
    assert not issues, f"conf/model/{name}.yaml config vs {cls.__name__}:\n" + "\n".join(issues)


def module_parameters() -> dict:
    """ResidualLitModule's parameters that a model's YAML sets (the others the training run fills)."""
    from aermani.training.module import ResidualLitModule

    params = keyword_parameters(ResidualLitModule, skip=("self", "model_name", "model_config", "spec", "val_seed"))
    params.pop("optimizer")  # its default None builds nothing; only a config names the optimizer and its rate
    return params


def test_the_run_passes_exactly_the_module_options():
    from aermani.training.run import MODULE_OPTIONS

    assert sorted(MODULE_OPTIONS) == sorted([*module_parameters(), "optimizer"])


@pytest.mark.parametrize("name", MODEL_OPTIONS)
def test_model_yaml_states_every_training_option(name):
    from aermani.training.run import MODULE_OPTIONS

    node = composed_model(name)
    options = {k: v for k, v in node.items() if k not in ("name", "config")}
    required = {k: inspect.Parameter.empty for k in MODULE_OPTIONS}  # any value, but stated
    issues = yaml_vs_parameters(options, required, "ResidualLitModule")
    assert not issues, f"conf/model/{name}.yaml:\n" + "\n".join(issues)


def test_training_module_defaults_are_the_default_models():
    default = composed_model()
    options = {k: default[k] for k in module_parameters()}
    issues = yaml_vs_parameters(options, module_parameters(), "ResidualLitModule")
    assert not issues, f"conf/model/{default['name']}.yaml vs ResidualLitModule:\n" + "\n".join(issues)


def test_the_model_check_sees_a_difference():
    from aermani.models.mlp import MLPResidual

    params = keyword_parameters(MLPResidual)
    y = composed_model("mlp")["config"]
    assert yaml_vs_parameters(y, params, "M") == []
    assert yaml_vs_parameters({**y, "lipschitz": 8.0}, params, "M") == ["lipschitz: YAML 8.0 != M default 16.0"]
    assert yaml_vs_parameters({**y, "width": 3}, params, "M") == ["width: in the YAML, not a parameter of M"]
    y.pop("hidden")
    assert yaml_vs_parameters(y, params, "M") == ["hidden: a parameter of M missing from the YAML"]
    assert yaml_vs_parameters({}, {"k": inspect.Parameter.empty}, "M") == [
        "k: a required parameter of M missing from the YAML"]
