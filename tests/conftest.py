"""Shared test helpers: Hydra compose for the apps' configs, on a clean GlobalHydra; a scripted policy.pt."""

import os
import warnings
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

import valve_torchrl.config as vconfig
from valve_torchrl.entry import to_typed

os.environ.setdefault("WANDB_MODE", "offline")
torch.set_num_threads(2)


def _composed(config_name: str, overrides, convert: bool):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(vconfig.CONF_DIR), version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=list(overrides or []))
        # Inside the context, as the app does inside its own: the boundary composes further options.
        return to_typed(config_name, cfg) if convert else cfg


@pytest.fixture
def compose_cfg():
    """``compose_cfg(config_name, overrides)`` -> DictConfig, as the app would see it."""
    yield lambda config_name, overrides=None: _composed(config_name, overrides, convert=False)
    GlobalHydra.instance().clear()


@pytest.fixture
def app_cfg():
    """``app_cfg(config_name, overrides)`` -> what the app hands to the library (``entry.to_typed``):
    a ``TrainPlan``, an ``EvaluationPlan``, a ``StabilityConfig`` or a ``ReportConfig``."""
    yield lambda config_name, overrides=None: _composed(config_name, overrides, convert=True)
    GlobalHydra.instance().clear()


class ScriptedPolicy(torch.nn.Module):
    """A fixed (y, e, int e) -> % map with a sample time, standing in for a trained policy.pt.

    (This module has no ``from __future__ import annotations``: TorchScript reads the class's
    annotations, and cannot resolve them as strings.)"""

    agent_dt: float

    def __init__(self, gain: float):
        super().__init__()
        self.agent_dt = 1.0
        self.gain = gain

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return (13.1 + self.gain * obs[..., 1:2] + 0.01 * obs[..., 2:3]).clamp(0.0, 100.0)


@pytest.fixture
def scripted_policy():
    """``scripted_policy(path, gain=2.0)`` -> path: :class:`ScriptedPolicy` saved as TorchScript there."""

    def save(path, gain: float = 2.0) -> Path:
        with warnings.catch_warnings():  # torch 2.13 deprecates jit.script; policy.pt is TorchScript
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.jit.script(ScriptedPolicy(gain)).save(str(path))
        return Path(path)

    return save
