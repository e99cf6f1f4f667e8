"""The one registration of schemas and resolvers with Hydra and OmegaConf (``register``).

- each config group's schema as ``<group>/base_<group>``: every option of the group starts with
  ``defaults: [base_<group>, _self_]``, so Hydra checks its keys and types when it composes,
  whichever app composes it (Hydra's "extending configs" pattern);
- the ``algo`` group's options, whose keys differ by algorithm, each as ``algo/base_<name>``
  (``schemas.ALGO_SCHEMAS``: subclasses of ``AlgoConfig``, the type of ``TrainConfig.algo``);
- each app's schema as ``base_<app>`` (``train``, ``evaluate``, ``stability``, ``report``,
  ``frontier``);
- the resolvers the YAML uses: ``mul``, ``max``, ``nominal`` (the nominal plant of
  ``plant.nominal``), ``path_safe`` (job directory names), ``first_set`` (the report's logs) and
  ``geomspace`` (the frontier's grids).

Controller options are typed by their own registry (``controllers.CONTROLLERS``), from their
``kind``, when the entry point converts them.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import asdict

from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from valve_torchrl.config.schemas import (
    ALGO_SCHEMAS,
    ActionConfig,
    AgentConfig,
    CurriculumConfig,
    EvaluateConfig,
    ExplorationConfig,
    FrontierConfig,
    GradeConfig,
    LoggerConfig,
    NoiseConfig,
    ObsConfig,
    PlantConfig,
    ReferenceConfig,
    ReportConfig,
    RewardConfig,
    StabilityConfig,
    TrainConfig,
    ValveConfig,
)
from valve_torchrl.plant.nominal import NOMINAL
from valve_torchrl.registry import ConfigError

__all__ = ["APP_SCHEMAS", "GROUP_SCHEMAS", "path_safe", "register"]

#: Config group -> the schema its options extend (``<group>/base_<group>``).
GROUP_SCHEMAS = {
    "plant": PlantConfig,
    "valve": ValveConfig,
    "grade": GradeConfig,
    "noise": NoiseConfig,
    "reference": ReferenceConfig,
    "reward": RewardConfig,
    "obs": ObsConfig,
    "action": ActionConfig,
    "agent": AgentConfig,
    "exploration": ExplorationConfig,
    "logger": LoggerConfig,
    "curriculum": CurriculumConfig,
}

#: App config name -> its schema (``base_<app>``).
APP_SCHEMAS = {"train": TrainConfig, "evaluate": EvaluateConfig, "stability": StabilityConfig,
               "report": ReportConfig, "frontier": FrontierConfig}


def _mul(*xs: float) -> float:
    return math.prod(float(x) for x in xs)


def _nominal(key: str) -> float:
    values = asdict(NOMINAL)
    if key not in values:
        raise KeyError(f"${{nominal:{key}}}: the nominal plant has {sorted(values)}")
    return values[key]


def path_safe(text: str) -> str:
    """A job directory name that a Hydra override takes unquoted (``policy=<dir>/policy.pt``).

    Hydra's grammar refuses ``=``, ``,``, brackets and quotes in an unquoted value; the train
    app's ``override_dirname`` already joins with ``:`` and ``+``, and list values such as
    ``[64,64]`` become ``64-64`` here.
    """
    return re.sub(r"[\[\]'\" ]", "", str(text)).replace(",", "-")


def _geomspace(low: float, high: float, n: int) -> list[float]:
    """``n`` log-spaced values from ``low`` to ``high`` (both positive), rounded to 6 significant digits
    (the frontier's grids, ``${geomspace:low,high,n}``)."""
    low, high, n = float(low), float(high), int(n)
    if not (low > 0 and high > 0 and n >= 1):
        raise ConfigError(f"geomspace needs positive low, high and n >= 1, got ({low}, {high}, {n})")
    if n == 1:
        return [low]
    return [float(f"{low * (high / low) ** (i / (n - 1)):.6g}") for i in range(n)]


def _first_set(*xs):
    """The first of ``xs`` that is set (OmegaConf has no "first non-null" interpolation)."""
    return next((x for x in xs if x not in (None, "None", "null")), "runs")


_RESOLVERS = {"mul": _mul, "max": lambda *xs: max(float(x) for x in xs), "nominal": _nominal,
              "path_safe": path_safe, "first_set": _first_set, "geomspace": _geomspace}


def register() -> None:
    """Register every schema and resolver (idempotent; ``valve_torchrl.config`` calls it once)."""
    for name, fn in _RESOLVERS.items():
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, fn)
    # conf/hydra/launcher/<name>.yaml shares its name with the launcher plugin's schema on purpose:
    # Hydra then validates our settings against the plugin's dataclass. Each file is complete
    # (_target_ and every field), so it stays valid when Hydra stops matching schemas by name.
    warnings.filterwarnings("ignore", message=r"\s*'hydra/launcher/\w+' is validated against ConfigStore schema")
    cs = ConfigStore.instance()
    for group, schema in GROUP_SCHEMAS.items():
        cs.store(group=group, name=f"base_{group}", node=schema)
    for name, schema in ALGO_SCHEMAS.items():
        cs.store(group="algo", name=f"base_{name}", node=schema)
    for app, schema in APP_SCHEMAS.items():
        cs.store(name=f"base_{app}", node=schema)
