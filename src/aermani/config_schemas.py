"""Every config group's schema, registered in Hydra's ConfigStore: the dataclass is the one home of a group's
defaults and their documentation.

A group's YAML option starts with ``defaults: [_schema, _self_]`` and states only what differs from its schema, so
Hydra merges it over the dataclass and type-checks every value and override at composition (a typo or a string
where a number belongs is refused with the key's name before any work). A group whose options need different
schemas registers one per option kind under ``_<kind>_schema``; the model group's options share the training
module's options (conf/model/_module.yaml) and take their ``config`` node from the model's config dataclass
(models/registry.py). Adding a schema is one row of SCHEMAS.

Importing this module registers them. Hydra imports it when it starts (src/hydra_plugins/aermani_schemas.py), so
whatever composes the shipped configs has them.
"""

from __future__ import annotations

from hydra.core.config_store import ConfigStore

from aermani.accel.switch import AccelConfig
from aermani.control.asmc import ASMCConfig
from aermani.control.mission import MissionConfig
from aermani.data.config import DataConfig
from aermani.eval.closed_loop import ClosedLoopConfig
from aermani.eval.open_loop import OpenLoopConfig
from aermani.models.registry import MODELS, config_class
from aermani.models.window import WindowConfig
from aermani.runtime.predictor_options import PredictorOptions
from aermani.sim.params import SimParams
from aermani.vehicle import VehicleConfig

# (group, name in the group, dataclass)
SCHEMAS = (
    ("sim", "_schema", SimParams),
    ("controller", "_schema", ASMCConfig),
    ("mission", "_schema", MissionConfig),
    ("window", "_schema", WindowConfig),
    ("data", "_schema", DataConfig),
    ("eval", "_open_loop_schema", OpenLoopConfig),
    ("eval", "_closed_loop_schema", ClosedLoopConfig),
    ("predictor", "_schema", PredictorOptions),
    ("vehicle", "_schema", VehicleConfig),
    ("accel", "_schema", AccelConfig),
    # a model's settings (model.config), selected by its YAML's defaults (config: <model>)
    *(("model/config", name, config_class(name)) for name in MODELS),
)


def register(store: ConfigStore | None = None) -> None:
    store = store or ConfigStore.instance()
    for group, name, cls in SCHEMAS:
        store.store(group=group, name=name, node=cls)


register()
