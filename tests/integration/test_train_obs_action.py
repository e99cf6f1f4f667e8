"""Training with ``obs=`` and ``action=`` other than the paper's, at a tiny budget: the networks follow
the observation's width, ``policy.pt`` and the checkpoint declare both, the evaluation builds the
declared input, and a checkpoint of another observation or action is refused."""

from __future__ import annotations

import json
import math

import pytest
import torch

from valve_torchrl.checkpoint import CheckpointError, load_checkpoint
from valve_torchrl.controllers.policy import load_policy
from valve_torchrl.evaluation import run_evaluation
from valve_torchrl.training.curriculum import run_training

TINY = ["grade=I_1", "train.episodes=4", "env.num_envs=2", "agent.compile=false", "train.progress=false",
        "logger=none", "train.validate_every=4"]
K, T = 3.8163, 156.46


@pytest.fixture(scope="module")
def history_residual(tmp_path_factory):
    """A finished stage with obs=history (k = 2) and action=residual_pi on grade I.1 (L = 0.1 s)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from valve_torchrl.config import CONF_DIR
    from valve_torchrl.entry import train_plan

    out = tmp_path_factory.mktemp("history_residual")
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        plan = train_plan(compose("train", overrides=[*TINY, "obs=history", "obs.k=2", "action=residual_pi"]))
    GlobalHydra.instance().clear()
    run_training(plan, out)
    return out


def test_the_stage_declares_its_observation_and_action(history_residual):
    policy = load_policy(history_residual / "policy.pt")
    assert policy.obs_kind == "history" and policy.obs_k == 2
    assert list(policy.obs_keys) == ["y", "e", "int_e", "y_1", "u_1", "y_2", "u_2"]
    assert policy.action_kind == "residual_pi" and policy.action_delta_max == 10.0
    # SIMC at tau_c = 20 s on the stage's plant, grade I.1's delay L = 0.1 s (Skogestad 2003)
    Kp = T / (K * (20.0 + 0.1))
    assert math.isclose(policy.action_Kp, Kp, rel_tol=1e-12)
    assert math.isclose(policy.action_Ki, Kp / min(T, 4 * 20.1), rel_tol=1e-12)
    state = load_checkpoint(history_residual / "checkpoint.pt")
    sig = state["signature"]
    assert sig["observation_shape"] == [7] and sig["obs_kind"] == "history" and sig["obs_k"] == 2
    assert sig["obs_loc"] == [60.0, 0.0, 0.0, 60.0, 50.0, 60.0, 50.0]
    assert sig["obs_scale"] == [25.0, 25.0, 1000.0, 25.0, 50.0, 25.0, 50.0]
    assert sig["action_kind"] == "residual_pi" and sig["action_delta_max"] == 10.0
    assert state["policy_io"]["Kp"] == policy.action_Kp
    actor_in = state["loss"]["actor_network_params.module.0.module.0.weight"]
    assert actor_in.shape == (3, 7)  # FC(3) on the 7-wide observation


def test_the_checkpoint_rebuilds_what_the_policy_file_computes(history_residual):
    from_ts = load_policy(history_residual / "policy.pt")
    from_ckpt = load_policy(history_residual / "checkpoint.pt")
    assert (from_ckpt.obs_kind, from_ckpt.action_kind, from_ckpt.action_Kp) == (
        from_ts.obs_kind, from_ts.action_kind, from_ts.action_Kp)
    obs = torch.randn(500, 7) * 30.0 + 40.0
    with torch.no_grad():
        torch.testing.assert_close(from_ckpt(obs), from_ts(obs), rtol=0, atol=0)


def test_the_evaluation_builds_the_declared_input(history_residual, app_cfg, tmp_path):
    over = ["experiment=expt2_benchmark", "controllers=[ddpg,pid]", "sim.duration=300", "figures=false"]
    for name in ("policy.pt", "checkpoint.pt"):
        run_evaluation(app_cfg("evaluate", [*over, f"policy={history_residual / name}"]), tmp_path / name)
    a, b = (json.loads((tmp_path / n / "metrics.json").read_text()) for n in ("policy.pt", "checkpoint.pt"))
    assert a == b and math.isfinite(a["ddpg"]["iae"])


@pytest.mark.parametrize(("override", "found"), [
    (["obs=paper", "action=residual_pi"], r"obs_kind: checkpoint has 'history', this run needs 'paper'"),
    (["obs=history", "obs.k=2", "action=incremental"], r"action_kind: checkpoint has 'residual_pi', this run "
                                                       r"needs 'incremental'"),
    (["obs=history", "obs.k=3", "action=residual_pi"], r"obs_k: checkpoint has 2, this run needs 3"),
    (["obs=history", "obs.k=2", "action=residual_pi", "action.delta_max=5"], r"action_delta_max: checkpoint "
                                                                              r"has 10.0, this run needs 5.0"),
])
def test_a_checkpoint_of_another_observation_or_action_is_refused(history_residual, override, found, app_cfg,
                                                                   tmp_path):
    src = history_residual / "checkpoint.pt"
    with pytest.raises(CheckpointError, match=found):
        run_training(app_cfg("train", [*TINY, *override, f"init_from={src}"]), tmp_path)
    assert not (tmp_path / "checkpoint.pt").exists() and not (tmp_path / "policy.pt").exists()


def test_a_checkpoint_from_before_obs_and_action_still_loads(app_cfg, tmp_path):
    """Checkpoints written before obs= and action= imply the paper's observation and absolute action."""
    run_training(app_cfg("train", TINY), tmp_path / "a")
    old = load_checkpoint(tmp_path / "a" / "checkpoint.pt")
    del old["policy_io"]
    for key in ("obs_kind", "obs_k", "action_kind", "action_delta_max"):
        del old["signature"][key]
    old_path = tmp_path / "checkpoint_old.pt"
    torch.save(old, old_path)
    rebuilt = load_policy(old_path)
    assert rebuilt.obs_kind == "paper" and rebuilt.action_kind == "absolute"
    obs = torch.randn(100, 3) * 25.0 + 50.0
    with torch.no_grad():
        torch.testing.assert_close(rebuilt(obs), load_policy(tmp_path / "a" / "policy.pt")(obs), rtol=0, atol=0)
    run_training(app_cfg("train", [*TINY, f"init_from={old_path}"]), tmp_path / "b")
    assert (tmp_path / "b" / "policy.pt").is_file()


@pytest.mark.parametrize(("override", "message"), [
    ("obs=sensor_fusion", r"Could not find 'obs/sensor_fusion'"),
    ("obs.kind=sensor_fusion", r"obs.kind must be one of \[.+\], got 'sensor_fusion'"),
    ("action.kind=jerk", r"action.kind must be one of \[.+\], got 'jerk'"),
    ("obs.k=2", r"obs.k applies to obs=history only"),
])
def test_an_unknown_or_misplaced_obs_or_action_key_is_refused_and_nothing_written(override, message, app_cfg,
                                                                                  tmp_path):
    from hydra.errors import HydraException

    from valve_torchrl.config import ConfigError

    with pytest.raises((ConfigError, HydraException), match=message):
        run_training(app_cfg("train", [*TINY, override]), tmp_path)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(("override", "message"), [
    # the ranges table (config/ranges.py) refuses it first: "obs.k must be >= 1 (past (y, u) pairs) or null"
    (["obs=history", "obs.k=0"], r"obs\.k must be >= 1 \(past \(y, u\) pairs\)"),
    (["action=incremental", "action.delta_max=0"], r"action.delta_max must be > 0"),
    (["action=residual_pi", "action.tau_c=-5"], r"action.tau_c must be > 0 s"),
    (["curriculum=graded", "action=residual_pi", "action.tau_c=null", "plant.L=0"], r"action.tau_c must be > 0 s"),
    # issue 14's identity command map makes the action the command: only action=absolute takes it
    (["action=incremental", "env.command_map=identity"],
     r"action=incremental .*needs env\.command_map=affine; env\.command_map=identity"),
    (["reading=author_code", "action=residual_pi"],
     r"action=residual_pi .*needs env\.command_map=affine; env\.command_map=identity"),
])
def test_a_bad_obs_or_action_value_is_refused_naming_the_key_and_nothing_written(override, message, app_cfg,
                                                                                 tmp_path):
    from valve_torchrl.config import ConfigError

    with pytest.raises(ConfigError, match=message):
        run_training(app_cfg("train", [*TINY, *override]), tmp_path)
    assert not any(tmp_path.iterdir())
