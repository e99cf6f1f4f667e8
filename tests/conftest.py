"""Shared test helpers: Hydra compose for the apps' configs, on a clean GlobalHydra."""

from __future__ import annotations

import os

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

import valve_torchrl.config as vconfig

os.environ.setdefault("WANDB_MODE", "offline")
torch.set_num_threads(2)


@pytest.fixture
def compose_cfg():
    """``compose_cfg(config_name, overrides)`` -> DictConfig, as the app would see it."""

    def _compose(config_name: str, overrides: list[str] | None = None):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(vconfig.CONF_DIR), version_base="1.3"):
            return compose(config_name=config_name, overrides=list(overrides or []))

    yield _compose
    GlobalHydra.instance().clear()
