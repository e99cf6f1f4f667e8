"""The DDPG parts: network shapes, the fused soft update, compiled updates, and the export."""

import copy

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from valve_torchrl.agents.ddpg import TwoPathCritic, make_actor, make_critic, make_loss
from valve_torchrl.agents.export import export_policy
from valve_torchrl.controllers.policy import load_policy
from valve_torchrl.envs.valve_env import ValveEnv
from valve_torchrl.training.stage import _LOSS_KEYS, _make_update

SPEC = ValveEnv(batch_size=[1]).action_spec_unbatched
LOC, SCALE = [60.0, 0.0, 0.0], [25.0, 25.0, 1000.0]


def batch(n=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({
        "observation": torch.randn(n, 3, generator=g), "action": torch.rand(n, 1, generator=g) * 2 - 1,
        ("next", "observation"): torch.randn(n, 3, generator=g), ("next", "reward"): torch.randn(n, 1, generator=g),
        ("next", "done"): torch.zeros(n, 1, dtype=torch.bool), ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
    }, [n])


def test_paper_actor_shape_and_bounds():
    actor = make_actor(SPEC, [3], "tanh")
    n_params = sum(p.numel() for p in actor.parameters())
    assert n_params == (3 * 3 + 3) + (3 * 1 + 1)  # FC(3) and FC(1)
    out = actor(TensorDict({"observation": 100 * torch.randn(1000, 3)}, [1000]))["action"]
    assert out.shape == (1000, 1) and out.abs().max() <= 1.0


def test_two_path_critic_is_the_paper_network():
    torch.manual_seed(0)
    net = TwoPathCritic(3, 1, (50, 25), 25)
    assert sum(p.numel() for p in net.parameters()) == (3 * 50 + 50) + (50 * 25 + 25) + (1 * 25 + 25) + (25 + 1)
    obs, act = torch.randn(7, 3), torch.randn(7, 1)
    s1, s2 = net.state_path[0], net.state_path[2]
    manual = torch.relu(s2(torch.relu(s1(obs))) + net.action_path(act))
    torch.testing.assert_close(net(obs, act), net.head[1](manual))
    with pytest.raises(ValueError, match="must equal action_cells"):
        TwoPathCritic(3, 1, (50, 20), 25)


def test_fused_soft_update_equals_torchrl_soft_update():
    torch.manual_seed(0)
    actor, critic = make_actor(SPEC, [3], "tanh"), make_critic([50, 25], 25)
    loss, fused = make_loss(actor, critic, 0.9, 1e-3)
    twin = copy.deepcopy(loss)
    ref = SoftUpdate(twin, tau=1e-3)
    for _ in range(3):  # move the sources, then both updaters
        for lo in (loss, twin):
            with torch.no_grad():
                for p in lo.parameters():
                    p.add_(0.01)
        fused.step()
        ref.step()
    sd, sd_ref = loss.state_dict(), twin.state_dict()
    for k in sd:
        torch.testing.assert_close(sd[k], sd_ref[k], rtol=0, atol=1e-7, msg=k)


def _build(seed):
    torch.manual_seed(seed)
    actor, critic = make_actor(SPEC, [3], "tanh"), make_critic([50, 25], 25)
    loss, upd = make_loss(actor, critic, 0.9, 1e-3)
    ap, cp = list(loss.actor_network_params.values(True, True)), list(loss.value_network_params.values(True, True))
    opt = torch.optim.Adam([{"params": ap, "lr": 1e-2}, {"params": cp, "lr": 1e-2}])
    return loss, upd, ap, cp, opt


def test_compiled_update_equals_eager_for_consecutive_modules():
    """The compiled forward guards only on tensors; a second loss module must still be its own."""
    results = {}
    for compiled in (False, True):
        for seed in (0, 1):  # two modules in a row, as consecutive curriculum stages build them
            loss, upd, ap, cp, opt = _build(seed)
            update = _make_update(loss, opt, upd, ap, cp, 1.0, compiled)
            for i in range(3):
                b = batch(seed=i)
                update(*(b.get(k) for k in _LOSS_KEYS))
            results[compiled, seed] = torch.cat([p.detach().flatten() for p in ap + cp])
    for seed in (0, 1):
        torch.testing.assert_close(results[True, seed], results[False, seed], rtol=0, atol=1e-6)
    assert (results[False, 0] - results[False, 1]).abs().max() > 1e-3


def test_exported_policy_equals_actor_in_percent(tmp_path):
    torch.manual_seed(0)
    actor = make_actor(SPEC, [3], "tanh")
    path = export_policy(actor, LOC, SCALE, SPEC, 1.0, tmp_path / "policy.pt")
    module = load_policy(path)
    obs = torch.stack([torch.rand(500) * 120, torch.randn(500) * 40, torch.randn(500) * 2000], -1)
    norm = (obs - torch.tensor(LOC)) / torch.tensor(SCALE)
    a = actor(TensorDict({"observation": norm}, [500]))["action"]
    torch.testing.assert_close(module(obs), 50.0 * (a + 1.0), rtol=0, atol=1e-5)
    assert module.agent_dt == 1.0
    assert module(obs[None]).shape == (1, 500, 1)  # any leading shape
    np.testing.assert_array_less(-1e-6, module(obs).detach().numpy())
