"""A stage trained with issue 14's reading switches and issue 15's ``obs=``/``action=`` together: its
``policy.pt`` and checkpoint declare both sets, ``policy=checkpoint.pt`` rebuilds the same policy, and
the evaluation runs it."""

from __future__ import annotations

import json
import math

import torch

from valve_torchrl.agents.rebuild import load_checkpoint_policy
from valve_torchrl.checkpoint import load_checkpoint
from valve_torchrl.controllers.policy import (
    EulerPolicyController,
    declared,
    load_policy,
    policy_controller,
)
from valve_torchrl.evaluation import run_evaluation
from valve_torchrl.training.curriculum import run_training

TINY = ["grade=I_1", "train.episodes=4", "env.num_envs=2", "agent.compile=false", "train.progress=false",
        "logger=none", "train.validate_every=4"]
BOTH = ["obs=prev_command", "action=incremental", "action.delta_max=5", "env.error_integral=euler",
        "env.obs_norm=false", "agent.actor.head=linear"]


def test_a_stage_with_both_features_declares_both_and_rebuilds_from_its_checkpoint(app_cfg, tmp_path):
    run_training(app_cfg("train", [*TINY, *BOTH]), tmp_path / "run")
    policy = load_policy(tmp_path / "run" / "policy.pt")
    assert declared(policy) == {"head": "linear", "command_map": "affine", "obs_norm": False, "error_integral": "euler"}
    assert (policy.obs_kind, list(policy.obs_keys)) == ("prev_command", ["y", "e", "int_e", "u_prev"])
    assert (policy.action_kind, policy.action_delta_max) == ("incremental", 5.0)
    assert policy.loc.tolist() == [0.0] * 4 and policy.scale.tolist() == [1.0] * 4  # obs_norm=false, width 4
    assert type(policy_controller(policy)) is EulerPolicyController
    sig = load_checkpoint(tmp_path / "run" / "checkpoint.pt")["signature"]
    assert (sig["actor_head"], sig["command_map"], sig["obs_norm"], sig["error_integral"]) == (
        "linear", "affine", False, "euler")
    assert (sig["obs_kind"], sig["action_kind"], sig["action_delta_max"], sig["observation_shape"]) == (
        "prev_command", "incremental", 5.0, [4])
    rebuilt = load_checkpoint_policy(tmp_path / "run" / "checkpoint.pt")
    assert declared(rebuilt) == declared(policy) and rebuilt.obs_keys == list(policy.obs_keys)
    obs = torch.randn(200, 4) * 30.0 + 40.0
    with torch.no_grad():
        torch.testing.assert_close(rebuilt(obs), policy(obs), rtol=0, atol=0)
        assert float(policy(obs).abs().max()) <= 5.0  # delta_max times the clipped linear output
    # the evaluation builds the declared input around the Euler sum and applies the incremental map;
    # the file and its checkpoint evaluate alike
    over = ["experiment=expt1_constant", "controllers=[ddpg]", "sim.duration=120", "figures=false"]
    for name in ("policy.pt", "checkpoint.pt"):
        run_evaluation(app_cfg("evaluate", [*over, f"policy={tmp_path / 'run' / name}"]), tmp_path / name)
    a, b = (json.loads((tmp_path / n / "metrics.json").read_text()) for n in ("policy.pt", "checkpoint.pt"))
    assert a == b and math.isfinite(a["ddpg"]["iae"])
