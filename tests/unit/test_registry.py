"""Registries of options, the training state's checkpoint form, and the loggers' choices."""

import os

import pytest

from valve_torchrl.config import ConfigError, LoggerConfig
from valve_torchrl.registry import Registry
from valve_torchrl.training.loggers import LOGGERS
from valve_torchrl.training.state import TrainingState


def test_a_registry_lists_its_options_in_the_error_and_refuses_a_second_entry():
    reg = Registry("thing.kind")
    reg.register("a")(1)
    reg.add("b", 2)
    assert reg.get("b") == 2 and "a" in reg and list(reg) == ["a", "b"]
    with pytest.raises(ConfigError, match=r"^thing.kind must be one of \['a', 'b'\], got 'c'$"):
        reg.get("c")
    with pytest.raises(ValueError, match="registered twice"):
        reg.add("a", 3)
    assert reg.get("a") == 1


def test_every_group_registry_holds_the_documented_options():
    from valve_torchrl.agents.builder import ACTORS, ALGORITHMS
    from valve_torchrl.agents.ddpg import ACTOR_HEADS, EXPLORATION
    from valve_torchrl.controllers import CONTROLLERS
    from valve_torchrl.envs import COMMAND_MAPS, ENV_RESETS, ERROR_INTEGRALS
    from valve_torchrl.envs.rewards import REWARDS
    from valve_torchrl.plant.process import PROCESSES
    from valve_torchrl.training.keep import KEEP_RULES

    assert PROCESSES.names() == ["foptd", "perturbation", "foptd_perturbed"]
    assert REWARDS.names() == ["discrete", "continuous", "hybrid", "hybrid_max"]
    assert EXPLORATION.names() == ["ou", "gaussian", "none"] and ACTOR_HEADS.names() == ["tanh", "linear"]
    # the two readings' switches (README "Two readings of the paper")
    assert ENV_RESETS.names() == ["rest", "output_bias"] and COMMAND_MAPS.names() == ["affine", "identity"]
    assert ERROR_INTEGRALS.names() == ["continuous", "euler"] and KEEP_RULES.names() == ["last", "first_above"]
    assert ALGORITHMS.names() == ["ddpg", "td3", "sac"] and LOGGERS.names() == ["csv", "wandb", "none"]
    assert sorted(ACTORS.names()) == sorted(ALGORITHMS.names())  # every algorithm rebuilds its actor (agents.rebuild)
    assert CONTROLLERS.names() == ["pid", "open_loop", "policy", "capaci", "tuned_pi"]


def test_training_state_round_trips_and_refuses_unknown_counters():
    state = TrainingState(episodes=3, frames=450, returns=[1.0, 2.0, 3.5], validation={"episode": 3, "iae": 9.0})
    copy = TrainingState()
    copy.load_state_dict(state.state_dict())
    assert copy == state
    sd = state.state_dict()
    sd["returns"].append(99.0)  # a copy: the state is not aliased
    assert state.returns == [1.0, 2.0, 3.5]
    old = {k: v for k, v in state.state_dict().items() if k != "validation"}  # before the final validation
    copy.load_state_dict(old)
    assert copy.validation == {}
    with pytest.raises(ValueError, match=r"unknown counters \['epochs'\]"):
        copy.load_state_dict({**sd, "epochs": 1})


@pytest.mark.parametrize(("env", "offline"), [(None, True), ("offline", True), ("online", False), ("disabled", False)])
def test_wandb_is_offline_unless_the_user_set_a_mode(env, offline, monkeypatch, tmp_path):
    if env is None:
        monkeypatch.delenv("WANDB_MODE", raising=False)
    else:
        monkeypatch.setenv("WANDB_MODE", env)
    kwargs = LOGGERS.get("wandb")(LoggerConfig(kind="wandb"), tmp_path, "run")
    assert kwargs["logger_type"] == "wandb" and kwargs["wandb_kwargs"]["offline"] is offline
    assert os.environ["WANDB_MODE"] == (env or "offline")  # the user's choice is kept as it was


def test_csv_and_none_loggers(tmp_path):
    assert LOGGERS.get("none")(LoggerConfig(kind="none"), tmp_path, "run") is None
    assert LOGGERS.get("csv")(LoggerConfig(), tmp_path, "run") == {
        "logger_type": "csv", "logger_name": str(tmp_path / "logs"), "experiment_name": "run"}
