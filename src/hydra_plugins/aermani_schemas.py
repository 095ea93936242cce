"""Registers aermani's config schemas (aermani.config_schemas) in Hydra's ConfigStore.

Hydra imports every module of the ``hydra_plugins`` namespace when it starts (a command, or ``initialize`` +
``compose`` in a test or script), before it composes, so the shipped YAML files find the schemas they extend
(``defaults: [_schema, _self_]``) whoever composes them, with no import to remember.
"""

import aermani.config_schemas  # noqa: F401
