"""Which residual models exist: name -> its class and its config dataclass ("module:attribute"), each imported only
when that model is chosen (plain Python: the config schemas read the config classes before torch is imported)."""

from __future__ import annotations

import importlib

MODELS = {
    "regime_diffusion": ("aermani.models.diffusion:RegimeDiffusion",
                         "aermani.models.diffusion_config:RegimeDiffusionConfig"),
    "diffusion": ("aermani.models.diffusion:StateDiffusion", "aermani.models.diffusion_config:DiffusionConfig"),
    "mlp": ("aermani.models.mlp:MLPResidual", "aermani.models.mlp_config:MLPConfig"),
    "gp": ("aermani.models.gp:GPResidual", "aermani.models.gp_config:GPConfig"),
    "gpt2": ("aermani.models.gpt2:GPT2Residual", "aermani.models.gpt2_config:GPT2ResidualConfig"),
    "sysid": ("aermani.models.sysid:SysIDResidual", "aermani.models.sysid_config:SysIDConfig"),
    "linear": ("aermani.models.linear:LinearResidual", "aermani.models.linear_config:LinearConfig"),
}


def load_attribute(path: str):
    module, attr = path.split(":")
    return getattr(importlib.import_module(module), attr)


def check_name(name: str) -> None:
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; choose one of {sorted(MODELS)}")


def config_class(name: str) -> type:
    check_name(name)
    return load_attribute(MODELS[name][1])


def class_path(name: str) -> str:
    check_name(name)
    return MODELS[name][0]
