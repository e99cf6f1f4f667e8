"""The config system: schemas, their one registration with Hydra, and range checks.

- ``schemas``: one dataclass per group option and per app; physical defaults from
  ``plant.nominal.NOMINAL``;
- ``store.register``: the group schemas (``<group>/base_<group>``), the app schemas
  (``base_<app>``) and the resolvers, registered once, here, when the package is imported;
- ``ranges``: the allowed range of every numeric key, declared once (``RANGES``), and
  ``check_ranges``, which refuses a value outside it, naming the key;
- ``validation``: the checks of more than one key, lists and devices (kinds are checked by their
  registries);
- ``paths.CONF_DIR``: the apps' ``conf/``, found through the installed package (entry points and
  tests only).

Typed configs are made from the composed ``DictConfig`` at the entry points
(``valve_torchrl.entry``); library code takes these dataclasses. A controller option is typed by
its kind's registered schema: ``controllers.controller_config``.
"""

from __future__ import annotations

from valve_torchrl.config.paths import CONF_DIR
from valve_torchrl.config.schemas import *  # noqa: F403  (the schemas, listed in schemas.__all__)
from valve_torchrl.config.schemas import __all__ as _SCHEMAS
from valve_torchrl.config.store import path_safe, register
from valve_torchrl.config.validation import (
    check_device,
    check_multiple,
    check_numbers,
    check_ranges,
    require,
    validate_agent,
    validate_algo,
    validate_controller,
    validate_env,
    validate_evaluate,
    validate_noise,
    validate_physics,
    validate_reward,
    validate_train,
)
from valve_torchrl.registry import ConfigError

__all__ = [
    *_SCHEMAS,
    "CONF_DIR",
    "ConfigError",
    "check_device",
    "check_multiple",
    "check_numbers",
    "check_ranges",
    "path_safe",
    "register",
    "require",
    "validate_agent",
    "validate_algo",
    "validate_controller",
    "validate_env",
    "validate_evaluate",
    "validate_noise",
    "validate_physics",
    "validate_reward",
    "validate_train",
]

_path_safe = path_safe  # the name the sweep tests import


register()
