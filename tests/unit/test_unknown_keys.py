"""A key that no schema has is refused, naming it (``entry.refuse_unknown_keys``): Hydra's
``+key=value`` adds a key to a typed node, so a typo would compose and change nothing."""

from __future__ import annotations

import pytest

from valve_torchrl.config import ConfigError


@pytest.mark.parametrize(("app", "overrides", "key"), [
    ("train", ["+agent.lr_actr=0.1"], "agent.lr_actr"),
    ("train", ["+reward.sacle=2"], "reward.sacle"),
    ("train", ["+train.agnets=5"], "train.agnets"),
    ("train", ["+seeed=3"], "seeed"),
    ("train", ["curriculum=graded", "train.agents=2", "+valve.fs=1"], "valve.fs"),
    ("evaluate", ["experiment=expt1_constant", "+sim.durration=10"], "sim.durration"),
    ("frontier", ["experiment=expt2_benchmark", "+frontier.grid.kp=[1]"], "frontier.grid.kp"),
    ("stability", ["+tfest.orders=2"], "tfest"),  # a new top-level node: named where it is added
])
def test_a_misspelled_added_key_is_refused_naming_it(app, overrides, key, app_cfg):
    with pytest.raises(ConfigError, match=rf"unknown config key\(s\) \['{key.replace('.', '[.]')}'\]"):
        app_cfg(app, overrides)


@pytest.mark.parametrize(("app", "overrides", "read", "expected"), [
    # an open node: the sampler's keyword arguments, handed to hydra.utils.instantiate as given
    ("train", ["+agent.sampler.alpha=0.7"], lambda p: p.cfg.agent.sampler,
     {"_target_": "torchrl.data.RandomSampler", "alpha": 0.7}),
    ("train", ["recipe=wear_aware", "algo=sac"], lambda p: (p.cfg.obs.kind, p.cfg.algo.name), ("history", "sac")),
    ("train", ["reading=author_code", "curriculum=graded"], lambda p: (p.cfg.reading, len(p.stage_cfgs)),
     ("author_code", 7)),
    ("evaluate", ["experiment=expt6_perturbation"], lambda p: (p.experiment, len(p.cases)), ("expt6_perturbation", 2)),
])
def test_the_configs_own_keys_and_open_nodes_pass(app, overrides, read, expected, app_cfg):
    assert read(app_cfg(app, overrides)) == expected
