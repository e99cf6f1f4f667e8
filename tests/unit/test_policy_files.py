"""``policy=``: a TorchScript ``policy.pt`` (code) or a ``checkpoint.pt`` read as weights only.

The reference for a policy rebuilt from a checkpoint is the stage's own TorchScript ``policy.pt``,
scripted by ``torch.jit`` from the same actor at the same moment: both must compute the same
commands, and an evaluation with either must give the same metrics.
"""

from __future__ import annotations

import json
import random

import numpy as np
import pytest
import torch
from torchrl.data import Bounded

from valve_torchrl.agents.ddpg import make_actor
from valve_torchrl.agents.export import export_policy
from valve_torchrl.checkpoint import FORMAT_VERSION, CheckpointError, load_checkpoint
from valve_torchrl.controllers.policy import MissingPolicyError, PolicyError, load_policy
from valve_torchrl.evaluation import run_evaluation
from valve_torchrl.training.curriculum import run_training

TINY = ["grade=I_1", "train.episodes=4", "env.num_envs=2", "agent.compile=false", "train.progress=false",
        "logger=none"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A finished tiny stage: its final checkpoint.pt and policy.pt hold the same actor."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from valve_torchrl.config import CONF_DIR
    from valve_torchrl.entry import train_plan

    out = tmp_path_factory.mktemp("stage")
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        plan = train_plan(compose("train", overrides=TINY))
    GlobalHydra.instance().clear()
    run_training(plan, out)
    return out


def _observations(n=2000, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, 3, generator=g) * torch.tensor([25.0, 25.0, 1000.0]) + torch.tensor([60.0, 0.0, 0.0])


def test_checkpoint_policy_computes_what_the_torchscript_policy_computes(trained):
    from_ts = load_policy(trained / "policy.pt")
    from_ckpt = load_policy(trained / "checkpoint.pt")
    assert isinstance(from_ts, torch.jit.ScriptModule) and not isinstance(from_ckpt, torch.jit.ScriptModule)
    obs = _observations()
    with torch.no_grad():
        torch.testing.assert_close(from_ckpt(obs), from_ts(obs), rtol=0, atol=0)
    assert from_ckpt.agent_dt == from_ts.agent_dt == 1.0


def test_evaluating_a_checkpoint_gives_the_policy_files_metrics(trained, app_cfg, tmp_path):
    over = ["experiment=expt1_constant", "controller=ddpg", "sim.duration=100", "figures=false"]
    run_evaluation(app_cfg("evaluate", [*over, f"policy={trained / 'policy.pt'}"]), tmp_path / "ts")
    run_evaluation(app_cfg("evaluate", [*over, f"policy={trained / 'checkpoint.pt'}"]), tmp_path / "ckpt")
    a, b = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("ts", "ckpt"))
    assert a == b and np.isfinite(a["ddpg"]["iae"])


def test_a_checkpoint_is_never_run_as_code(trained, tmp_path, monkeypatch):
    """A TorchScript archive named checkpoint.pt is refused, and torch.jit.load is never called."""
    disguised = tmp_path / "checkpoint.pt"
    disguised.write_bytes((trained / "policy.pt").read_bytes())

    calls = []
    monkeypatch.setattr(torch.jit, "load", lambda *a, **k: calls.append(a))
    with pytest.raises(CheckpointError, match=r"checkpoint: .*checkpoint.pt is a TorchScript archive \(code\), "
                                              r"not a checkpoint; it is not loaded"):
        load_policy(disguised)
    assert calls == []


# seeds whose bytes make weights_only's unpickler raise UnpicklingError, IndexError, KeyError and
# UnicodeDecodeError (found by trying; each must come out as a CheckpointError)
@pytest.mark.parametrize("seed", [0, 2, 20, 195])
@pytest.mark.parametrize("name", ["checkpoint.pt", "stage.ckpt"])
def test_random_bytes_as_a_checkpoint_are_a_checkpoint_error(seed, name, tmp_path):
    path = tmp_path / name
    path.write_bytes(random.Random(seed).randbytes(256))
    with pytest.raises(CheckpointError, match=rf"checkpoint: .*{name} is corrupt or truncated, or not a checkpoint"):
        load_policy(path)
    with pytest.raises(CheckpointError, match="is corrupt or truncated"):  # init_from / resume take this path
        load_checkpoint(path)


def test_a_dict_without_a_signature_is_a_checkpoint_error(trained, tmp_path):
    plain = tmp_path / "checkpoint.pt"
    torch.save({"loss": {}}, plain)
    with pytest.raises(CheckpointError, match="is not a valve_torchrl checkpoint"):
        load_policy(plain)

    state = torch.load(trained / "checkpoint.pt", weights_only=True)
    assert state["format_version"] == FORMAT_VERSION
    del state["signature"]
    unsigned = tmp_path / "checkpoint_unsigned.pt"
    torch.save(state, unsigned)
    with pytest.raises(CheckpointError, match=r"has no 'signature'"):
        load_policy(unsigned)
    with pytest.raises(CheckpointError, match=r"has no 'signature'"):
        load_checkpoint(unsigned)


def test_a_signature_without_the_actors_keys_names_them(trained, tmp_path):
    state = torch.load(trained / "checkpoint.pt", weights_only=True)
    del state["signature"]["actor_hidden"], state["signature"]["obs_scale"]
    path = tmp_path / "checkpoint.pt"
    torch.save(state, path)
    with pytest.raises(CheckpointError, match=r"has no 'actor_hidden', 'obs_scale' in its signature"):
        load_policy(path)


def test_weights_that_do_not_fit_the_signature_are_a_checkpoint_error(trained, tmp_path):
    state = torch.load(trained / "checkpoint.pt", weights_only=True)
    state["signature"]["actor_hidden"] = [8]
    path = tmp_path / "checkpoint.pt"
    torch.save(state, path)
    with pytest.raises(CheckpointError, match="its actor weights do not fit its signature"):
        load_policy(path)


def _export(path, obs_dim=3, act_dim=1):
    spec = Bounded(-1.0, 1.0, shape=(act_dim,))
    actor = make_actor(spec, [3], "tanh", obs_dim=obs_dim)
    export_policy(actor, [0.0] * obs_dim, [1.0] * obs_dim, spec, 1.0, path)
    return path


def test_a_policy_with_the_wrong_input_shape_names_the_file_and_both_shapes(tmp_path):
    path = _export(tmp_path / "policy4.pt", obs_dim=4)
    with pytest.raises(PolicyError, match=rf"policy: {path} takes inputs of shape \(\.\.\., 4\), but this loop "
                                          r"feeds \(\.\.\., 3\)"):
        load_policy(path)


def test_a_checkpoint_with_the_wrong_input_shape_names_the_file_and_both_shapes(trained, tmp_path):
    state = torch.load(trained / "checkpoint.pt", weights_only=True)
    state["signature"]["observation_shape"] = [4]
    state["signature"]["obs_loc"], state["signature"]["obs_scale"] = [0.0] * 4, [1.0] * 4
    spec = Bounded(-1.0, 1.0, shape=(1,))
    actor = make_actor(spec, [3], "tanh", obs_dim=4)
    prefix = "actor_network_params."
    state["loss"] = {**{k: v for k, v in state["loss"].items() if not k.startswith(prefix)},
                     **{prefix + k: v for k, v in actor.state_dict().items()}}
    path = tmp_path / "checkpoint.pt"
    torch.save(state, path)
    with pytest.raises(PolicyError, match=r"takes inputs of shape \(\.\.\., 4\), but this loop feeds \(\.\.\., 3\)"):
        load_policy(path)


def test_a_policy_with_the_wrong_output_shape_names_both_shapes(tmp_path):
    path = _export(tmp_path / "policy.pt", act_dim=2)
    with pytest.raises(PolicyError, match=r"maps inputs of shape \(1, 3\) to \(1, 2\); this loop needs \(1, 1\)"):
        load_policy(path)


def test_missing_and_unreadable_policy_files(tmp_path):
    with pytest.raises(MissingPolicyError, match="needs policy=PATH"):
        load_policy(None)
    with pytest.raises(FileNotFoundError, match="no policy file at"):
        load_policy(tmp_path / "nowhere.pt")
    junk = tmp_path / "policy.pt"
    junk.write_bytes(random.Random(0).randbytes(256))
    with pytest.raises(PolicyError, match="is not a readable TorchScript policy"):
        load_policy(junk)


def test_a_checkpoint_under_another_name_gets_a_hint(trained, tmp_path):
    renamed = tmp_path / "stage_final.pt"
    renamed.write_bytes((trained / "checkpoint.pt").read_bytes())
    with pytest.raises(PolicyError, match=r"torch.save archive: a training checkpoint is read by name"):
        load_policy(renamed)
