"""Controllers behind the loop's one face (``plant.loop.Controller``), built from typed configs.

``CONTROLLERS`` is the one registry of controller kinds (``controller.kind``): each entry holds
the kind's schema (a dataclass) and its builder. A new controller option is a YAML file in
``conf/controller/`` with its ``kind``, plus one registration beside its code::

    @register_controller("pi_simc", SIMCConfig)
    def _simc(cfg: SIMCConfig, *, policy=None, plant=None) -> Controller:
        return PID(*simc_pi(plant.k, plant.T, plant.L, cfg.tau_c), ...)

Builders receive the run's plant config (``plant``), so that tuning rules can follow
``plant.k``, ``plant.T`` and ``plant.L``, and the ``policy=`` path for policy controllers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from valve_torchrl.config import (
    CapaciConfig,
    OpenLoopConfig,
    PIDConfig,
    PlantConfig,
    PolicyControllerConfig,
    TunedPIConfig,
    check_multiple,
)
from valve_torchrl.controllers.base import HeldCommand, OpenLoop
from valve_torchrl.controllers.pid import PID
from valve_torchrl.plant.loop import Controller
from valve_torchrl.registry import ConfigError, Registry

__all__ = ["CONTROLLERS", "PID", "ControllerOption", "HeldCommand", "OpenLoop", "controller_config",
           "make_controller", "register_controller"]


@dataclass(frozen=True)
class ControllerOption:
    """A controller kind: the schema of its config and the function that builds it."""

    schema: type
    build: Callable[..., Controller]


CONTROLLERS: Registry[ControllerOption] = Registry("controller.kind")


def register_controller(kind: str, schema: type) -> Callable:
    """Decorator: register ``build(cfg, *, policy, plant) -> Controller`` for ``kind``."""

    def deco(build: Callable[..., Controller]) -> Callable[..., Controller]:
        CONTROLLERS.add(kind, ControllerOption(schema, build))
        return build

    return deco


@register_controller("pid", PIDConfig)
def _pid(cfg: PIDConfig, **_) -> Controller:
    return PID(cfg.Kp, cfg.Ki, cfg.Kd, cfg.N, cfg.dt, cfg.saturate, cfg.anti_windup, cfg.u_min, cfg.u_max)


@register_controller("open_loop", OpenLoopConfig)
def _open_loop(cfg: OpenLoopConfig, **_) -> Controller:
    return OpenLoop(cfg.u, cfg.dt)


@register_controller("policy", PolicyControllerConfig)
def _policy(cfg: PolicyControllerConfig, *, policy: str | None = None, **_) -> Controller:
    from valve_torchrl.controllers.policy import load_policy, policy_controller

    return policy_controller(load_policy(cfg.path or policy), cfg.dt)  # fed the error integral it declares


@register_controller("capaci", CapaciConfig)
def _capaci(cfg: CapaciConfig, **_) -> Controller:
    from valve_torchrl.controllers.capaci import Capaci

    return Capaci.from_config(cfg)


@register_controller("tuned_pi", TunedPIConfig)
def _tuned_pi(cfg: TunedPIConfig, **_) -> Controller:
    """A PI whose gains follow a tuning rule of the plant's FOPTD model (issue 13's pi_* options)."""
    from valve_torchrl.controllers.tuning import make_tuned_pi

    return make_tuned_pi(cfg)


def controller_config(node: Any):
    """The typed config of a controller mapping (or ``DictConfig``), by its ``kind``.

    Raises
    ------
    ConfigError
        Unknown ``kind`` (the message lists the registered ones), or a key the schema lacks.
    """
    node = node if isinstance(node, DictConfig) else OmegaConf.create(node)
    option = CONTROLLERS.get(node.get("kind"))
    try:
        typed = OmegaConf.merge(OmegaConf.structured(option.schema), node)
    except OmegaConfBaseException as err:  # a key the schema lacks, or a value of the wrong type
        raise ConfigError(f"controller: {err}") from None
    return OmegaConf.to_object(typed)


def make_controller(cfg, h: float, policy: str | None = None, plant: PlantConfig | None = None) -> Controller:
    """The controller of a typed controller config; its sample time must be a multiple of ``h``."""
    ctrl = CONTROLLERS.get(cfg.kind).build(cfg, policy=policy, plant=plant)
    check_multiple(ctrl.dt, h, "controller.dt")
    return ctrl
