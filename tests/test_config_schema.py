"""Every shipped config option composes into its group's schema (aermani.config_schemas) and states only what
differs from it: each default has one home, the dataclass."""

from __future__ import annotations

import inspect

import pytest
import yaml
from omegaconf import OmegaConf

from aermani.config_schemas import SCHEMAS
from conftest import ROOT, compose_config

GROUPS = sorted({group for group, _, _ in SCHEMAS if "/" not in group})  # model/config: below


def registered(group: str) -> dict:
    """name -> dataclass of the schemas registered for ``group``."""
    return {name: cls for g, name, cls in SCHEMAS if g == group}


def options(group: str) -> list[str]:
    """The selectable options of a shipped group (files named _* are shared bases, not options)."""
    return sorted(p.stem for p in (ROOT / "conf" / group).glob("*.yaml") if not p.stem.startswith("_"))


def raw_yaml(group: str, option: str) -> dict:
    return yaml.safe_load((ROOT / "conf" / group / f"{option}.yaml").read_text()) or {}


def composed(group: str, option: str):
    return compose_config("train" if group == "model" else "eval", [f"{group}={option}"])[group]


def repeated_defaults(stated: dict, defaults: dict, where: str = "") -> list[str]:
    """The keys a YAML file states with exactly its schema's default value, one line each (empty: none)."""
    out = []
    for key, value in stated.items():
        if key == "defaults" or key not in defaults:
            continue
        if isinstance(value, dict) and isinstance(defaults[key], dict):
            out += repeated_defaults(value, defaults[key], f"{where}{key}.")
        elif value == defaults[key] and type(value) is type(defaults[key]):
            out.append(f"{where}{key}: {value!r} is the schema's default")
    return out


def schema_defaults(cls) -> dict:
    return OmegaConf.to_container(OmegaConf.structured(cls))


GROUP_OPTIONS = [(g, o) for g in GROUPS for o in options(g)]
IDS = [f"{g}/{o}" for g, o in GROUP_OPTIONS]


def test_every_schema_group_has_options():
    assert all(options(g) for g in GROUPS)
    assert {"sim", "controller", "mission", "window", "data", "eval", "predictor", "vehicle"} <= set(GROUPS)


@pytest.mark.parametrize("group,option", GROUP_OPTIONS, ids=IDS)
def test_every_option_composes_into_its_schema(group, option):
    """Composed as the commands do, typed by one of its group's schemas, and accepted by that schema's own checks
    (__post_init__)."""
    node = composed(group, option)
    cls = OmegaConf.get_type(node)
    assert cls in registered(group).values(), f"conf/{group}/{option}.yaml composes into {cls}, not a schema"
    assert isinstance(OmegaConf.to_object(node), cls)


@pytest.mark.parametrize("group,option", GROUP_OPTIONS, ids=IDS)
def test_no_option_repeats_a_schema_default(group, option):
    stated = raw_yaml(group, option)
    bases = stated.get("defaults", [])
    assert set(bases) & (set(registered(group)) | set(options(group))), f"conf/{group}/{option}.yaml names no schema"
    repeated = repeated_defaults(stated, schema_defaults(OmegaConf.get_type(composed(group, option))))
    assert not repeated, f"conf/{group}/{option}.yaml restates its schema:\n" + "\n".join(repeated)


def test_the_repeat_check_sees_a_repeat():
    from aermani.sim.params import SimParams

    defaults = schema_defaults(SimParams)
    assert repeated_defaults({"gravity": 9.81, "aero": {"gust_std": 0.5, "wind_mean": [1.0, 0.0, 0.0]}}, defaults) \
        == ["gravity: 9.81 is the schema's default", "aero.gust_std: 0.5 is the schema's default"]
    assert repeated_defaults({"physics_hz": 800.0, "effects": {"wind": True}}, defaults) == []
    from aermani.vehicle import VehicleConfig  # a platform without joints or actuation states neither

    assert repeated_defaults({"name": "v", "joint_names": [], "actuation": None}, schema_defaults(VehicleConfig)) \
        == ["joint_names: [] is the schema's default", "actuation: None is the schema's default"]


def test_an_override_is_type_checked_at_composition():
    from hydra.errors import ConfigCompositionException

    for override, key in (("sim.physics_hz=fast", "physics_hz"), ("controller.bogus=1", "bogus"),
                          ("eval.point_samples=many", "point_samples"), ("predictor.n_sample=2", "n_sample"),
                          ("data.batch_size=1.5", "batch_size"), ("vehicle.mbar=heavy", "mbar"),
                          ("vehicle.joint_names=3", "joint_names")):
        with pytest.raises(ConfigCompositionException, match=key):
            compose_config("eval", [override])
    with pytest.raises(ConfigCompositionException, match="trials"):
        compose_config("eval", ["eval=closed_loop", "eval.trials=ten"])


# -- the model group: the training module's options (model/_module.yaml) and the model's config dataclass ----------
MODELS = options("model")
TRAINABLE = [m for m in MODELS if m != "none"]


def test_every_model_option_is_a_registered_model():
    from aermani.models.registry import MODELS as REGISTERED

    assert TRAINABLE == sorted(REGISTERED)
    assert all(composed("model", name).name == name for name in MODELS)


@pytest.mark.parametrize("name", TRAINABLE)
def test_model_config_composes_into_its_dataclass(name):
    """model.config is typed by the model's config dataclass, which builds the model (the same model as
    `build_model(name, spec)` in Python: the defaults have one home)."""
    from aermani.models.base import WindowSpec, build_model
    from aermani.models.registry import config_class
    from aermani.vehicle import arm_vehicle

    node = composed("model", name)
    assert OmegaConf.get_type(node.config) is config_class(name)
    config = OmegaConf.to_container(node.config, resolve=True)
    spec = WindowSpec(**arm_vehicle().window_dims())
    assert build_model(name, spec, **config).config == build_model(name, spec).config
    repeated = repeated_defaults(raw_yaml("model", name).get("config", {}), schema_defaults(config_class(name)))
    assert not repeated, f"conf/model/{name}.yaml restates its config dataclass:\n" + "\n".join(repeated)


@pytest.mark.parametrize("name", TRAINABLE)
def test_model_yaml_states_only_how_its_training_differs(name):
    module = raw_yaml("model", "_module")
    stated = {k: v for k, v in raw_yaml("model", name).items() if k not in ("defaults", "name", "config")}
    repeated = repeated_defaults(stated, module)
    assert not repeated, f"conf/model/{name}.yaml restates model/_module.yaml:\n" + "\n".join(repeated)
    assert set(stated) <= set(module), f"conf/model/{name}.yaml: {set(stated) - set(module)} are no module options"


def test_the_module_yaml_holds_every_option_the_module_takes():
    """ResidualLitModule's keyword options have no Python defaults: _module.yaml states each one, the run adds the
    seed, and a model YAML can only change them."""
    from aermani.training.module import ResidualLitModule

    params = inspect.signature(ResidualLitModule.__init__).parameters.values()
    options_ = {p.name for p in params if p.kind is p.KEYWORD_ONLY}
    assert all(p.default is inspect.Parameter.empty for p in params if p.name != "self")
    module = raw_yaml("model", "_module")
    assert module["_target_"] == "aermani.training.module.ResidualLitModule"
    assert set(module) - {"_target_"} == options_ - {"val_seed"}


def test_the_run_builds_the_module_the_model_node_names():
    from aermani.models.base import WindowSpec
    from aermani.training.run import build_module
    from aermani.vehicle import arm_vehicle

    cfg = compose_config("train", ["model=mlp", "model.config.hidden=[8]", "model.ema_decay=0.5", "seed=3"])
    module = build_module(cfg, WindowSpec(**arm_vehicle().window_dims()))
    assert module.model.name == "mlp" and module.model.config["hidden"] == [8]
    assert module.hparams.ema_decay == 0.5 and module.hparams.val_seed == 3
    optimizer = module.optimizer_factory(params=module.model.parameters())
    assert optimizer.defaults["lr"] == 1.0e-3 and module.scheduler_factory is None
