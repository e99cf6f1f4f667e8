"""The ``recipe=`` group: a tested configuration in one word, and the default run untouched."""

from __future__ import annotations

from pathlib import Path

import pytest
from omegaconf import OmegaConf

GOLDEN = Path(__file__).resolve().parents[1] / "fixtures" / "golden"


@pytest.mark.parametrize(("golden", "overrides"), [("train_default_config.yaml", []),
                                                   ("train_graded_config.yaml", ["curriculum=graded"])])
def test_the_default_runs_compose_as_before_the_recipe_group(compose_cfg, golden, overrides):
    """``- recipe: null`` in conf/train.yaml adds no key: the composed config equals the one
    written before the group existed (the fixture), so every default run is unchanged."""
    cfg = compose_cfg("train", overrides)
    expected = OmegaConf.create((GOLDEN / golden).read_text())
    assert OmegaConf.to_container(cfg, resolve=False) == OmegaConf.to_container(expected, resolve=False)
