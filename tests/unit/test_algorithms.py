"""TD3, SAC and CAPS against their published definitions, computed by hand on tiny networks.

References: TorchRL's ``TD3Loss`` documentation and Fujimoto et al. 2018 (target policy
smoothing ``a' = clip(pi'(s') + clip(N(0, sigma^2), -c, c), low, high)``, the smaller of the two
target critics, the actor and the targets updated every ``d``-th update), TorchRL's ``TanhNormal``
(its deterministic sample is the tanh of the mean, mapped to the bounds), and Mysore et al. 2021
(CAPS: Euclidean distances between the actions of consecutive and of perturbed states).
"""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ValueOperator

from valve_torchrl.agents.builder import TRANSITION_KEYS, make_agent, make_update
from valve_torchrl.agents.caps import CAPSRegularizer, DeterministicAction
from valve_torchrl.agents.ddpg import NoExploration, make_actor
from valve_torchrl.agents.export import export_policy, exported_module
from valve_torchrl.agents.td3 import make_td3_loss
from valve_torchrl.config import (
    AgentConfig,
    CAPSConfig,
    ConfigError,
    ExplorationConfig,
    SACAlgoConfig,
    TD3AlgoConfig,
)
from valve_torchrl.controllers.policy import load_policy
from valve_torchrl.envs import COMMAND_MAPS
from valve_torchrl.envs.valve_env import ValveEnv

SPEC = ValveEnv(batch_size=[1]).action_spec_unbatched  # [-1, 1], shape (1,)
LOC, SCALE = [60.0, 0.0, 0.0], [25.0, 25.0, 1000.0]


def _batch(n: int, seed: int = 0, reward: float | None = None) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict({
        "observation": torch.randn(n, 3, generator=g), "action": torch.rand(n, 1, generator=g) * 2 - 1,
        ("next", "observation"): torch.randn(n, 3, generator=g),
        ("next", "reward"): torch.full((n, 1), reward) if reward is not None else torch.randn(n, 1, generator=g),
        ("next", "done"): torch.zeros(n, 1, dtype=torch.bool), ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
    }, [n])


# ------------------------------------------------------------------------------------- TD3
class LinearQ(nn.Module):
    """``Q(s, a) = w a + c``: a critic whose value at any action is known by hand."""

    def __init__(self, w: float, c: float):
        super().__init__()
        self.w, self.c = nn.Parameter(torch.tensor([w])), nn.Parameter(torch.tensor([c]))

    def forward(self, observation, action):
        return self.w * action + self.c


def _constant_actor(a0: float):
    """A paper-shaped actor whose output is ``a0`` for every state (zero weights, bias atanh(a0))."""
    actor = make_actor(SPEC, [3], "tanh")
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
        actor[0].module[-1].bias.fill_(math.atanh(a0))
    return actor


def _td3_targets(a0: float, policy_noise: float, noise_clip: float, r: float = 1.0, gamma: float = 0.9):
    torch.manual_seed(0)
    critics = [ValueOperator(LinearQ(2.0, 0.0), in_keys=["observation", "action"]),
               ValueOperator(LinearQ(-1.0, 0.5), in_keys=["observation", "action"])]
    loss, _ = make_td3_loss(_constant_actor(a0), critics, SPEC, gamma, 1e-3, policy_noise=policy_noise,
                            noise_clip=noise_clip)
    _, meta = loss.value_loss(_batch(512, reward=r))
    return meta["target_value"]


def _expected_target(a_next: float, r: float = 1.0, gamma: float = 0.9) -> float:
    return r + gamma * min(2.0 * a_next, -a_next + 0.5)  # the smaller of the two target critics


def test_td3_target_without_smoothing_noise_is_the_smaller_target_critic():
    targets = _td3_targets(0.3, policy_noise=0.2, noise_clip=0.0)
    torch.testing.assert_close(targets, torch.full_like(targets, _expected_target(0.3)), rtol=0, atol=1e-6)


@pytest.mark.parametrize(("a0", "clip", "actions"), [(0.3, 0.2, (0.1, 0.5)), (0.9, 0.5, (0.4, 1.0))])
def test_td3_target_smoothing_noise_is_clipped_then_the_action_to_its_bounds(a0, clip, actions):
    """A huge sigma puts the clipped noise at +-c: a' = clip(a0 +- c, -1, 1), so two target values."""
    targets = _td3_targets(a0, policy_noise=1e4, noise_clip=clip)
    expected = torch.tensor([_expected_target(a) for a in actions])
    nearest = (targets[:, None] - expected[None]).abs().min(1)
    assert float(nearest.values.max()) < 1e-5
    assert set(nearest.indices.tolist()) == {0, 1}  # both signs of the noise occur


def test_td3_target_on_the_author_codes_unbounded_spec_is_not_clamped():
    """Under env.command_map=identity with valve.clip=false nothing bounds a': a0 +- c, beyond 1 too."""
    unbounded = COMMAND_MAPS.get("identity")(False).spec((1,))
    actor = make_actor(unbounded, [3], "tanh", head="linear")
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
        actor[0].module[-1].bias.fill_(0.9)  # the linear head's output: 0.9 for every state
    torch.manual_seed(0)
    critics = [ValueOperator(LinearQ(2.0, 0.0), in_keys=["observation", "action"]),
               ValueOperator(LinearQ(-1.0, 0.5), in_keys=["observation", "action"])]
    loss, _ = make_td3_loss(actor, critics, unbounded, 0.9, 1e-3, policy_noise=1e4, noise_clip=0.5)
    targets = loss.value_loss(_batch(512, reward=1.0))[1]["target_value"]
    expected = torch.tensor([_expected_target(a) for a in (0.4, 1.4)])  # the bounded spec would give 1.0
    nearest = (targets[:, None] - expected[None]).abs().min(1)
    assert float(nearest.values.max()) < 1e-5 and set(nearest.indices.tolist()) == {0, 1}


@pytest.mark.parametrize(("command_map", "half"), [("affine", 1.0), ("identity", 50.0)])
def test_td3_smoothing_noise_is_in_half_travel_units_under_either_command_map(command_map, half):
    """algo.policy_noise 0.2 and noise_clip 0.5 are 10 % and 25 % of travel whether the action is in
    [-1, 1] (affine) or in % (identity, Bounded(0, 100))."""
    spec = COMMAND_MAPS.get(command_map)(True).spec((1,))
    agent = make_agent(AgentConfig(), ExplorationConfig(), spec, algo=TD3AlgoConfig(), obs_dim=3)
    assert (agent.loss.policy_noise, agent.loss.noise_clip) == (0.2 * half, 0.5 * half)


def _td3_agent(policy_delay: int, fast: bool = True):
    torch.manual_seed(0)
    agent_cfg = AgentConfig(lr_actor=1e-2, lr_critic=1e-2)
    return make_agent(agent_cfg, ExplorationConfig(), SPEC, fast_path=fast,
                      algo=TD3AlgoConfig(policy_delay=policy_delay), obs_dim=3)


def _flat(params) -> torch.Tensor:
    return torch.cat([p.detach().flatten().clone() for p in params])


def test_td3_delays_the_actor_and_the_targets_and_keeps_the_rhythm_across_a_resume():
    agent = _td3_agent(policy_delay=3)
    actor, critic = agent.param_groups
    targets = lambda: _flat(agent.loss.target_actor_network_params.values(True, True)) # noqa: E731
    update = make_update(agent, 1.0, compile=False)
    history = []
    for i in range(6):
        before = (_flat(actor), _flat(critic), targets())
        losses = update(*(_batch(64, seed=i).get(k) for k in TRANSITION_KEYS))
        after = (_flat(actor), _flat(critic), targets())
        history.append(tuple(not torch.equal(b, a) for b, a in zip(before, after, strict=True)) + (losses[0] is not None,))
    # (actor moved, critic moved, target actor moved, actor loss reported), updates 1..6
    assert history == [(False, True, False, False), (False, True, False, False), (True, True, True, True)] * 2
    # A resumed stage passes the updates done so far: the next update is the 3rd of its cycle.
    resumed = make_update(_td3_agent(policy_delay=3), 1.0, compile=False, first_update=2)
    assert resumed(*(_batch(64).get(k) for k in TRANSITION_KEYS))[0] is not None


@pytest.mark.parametrize("algo", [TD3AlgoConfig(), SACAlgoConfig()], ids=["td3", "sac"])
def test_fast_and_public_updates_agree_bit_for_bit(algo):
    """Each phase's FusedAdamStep (on its own groups) and the one-pass clipping against Adam.step and
    clip_grad_norm_, over updates whose gradients are clipped."""
    params, losses = {}, {}
    for fast in (True, False):
        torch.manual_seed(0)
        agent = make_agent(AgentConfig(lr_actor=1e-2, lr_critic=1e-2), ExplorationConfig(kind="none"), SPEC,
                           fast_path=fast, algo=algo, obs_dim=3)
        update = make_update(agent, 1.0, compile=False)
        torch.manual_seed(1)  # the losses draw noise (TD3's smoothing, SAC's samples)
        out = [update(*(_batch(64, seed=i).get(k) for k in TRANSITION_KEYS)) for i in range(6)]
        if fast:
            assert sum(s.short_steps for s in update.steppers) > 0
        params[fast] = torch.cat([t.detach().flatten() for t in agent.loss.state_dict().values()])
        losses[fast] = torch.stack([v for o in out for v in o if v is not None])
    torch.testing.assert_close(params[True], params[False], rtol=0, atol=0)
    torch.testing.assert_close(losses[True], losses[False], rtol=0, atol=0)


# ------------------------------------------------------------------------------------- SAC
def _sac_agent(**algo):
    torch.manual_seed(0)
    return make_agent(AgentConfig(), ExplorationConfig(kind="none"), SPEC, algo=SACAlgoConfig(**algo), obs_dim=3)


def test_sac_exports_its_deterministic_mode(tmp_path):
    agent = _sac_agent()
    with torch.no_grad():  # large weights, so that some actions saturate at the bounds
        for p in agent.actor.parameters():
            p.mul_(8.0)
    obs = torch.stack([torch.linspace(0, 120, 257), torch.linspace(-80, 80, 257), torch.linspace(-3e3, 3e3, 257)], -1)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        a = agent.actor(TensorDict({"observation": (obs - torch.tensor(LOC)) / torch.tensor(SCALE)}, [257]))["action"]
    expected = 50.0 * (a + 1.0)  # the valve command, % (SPEC's affine map of [-1, 1])
    assert float(a.abs().max()) > 0.999 and float(a.abs().min()) < 0.5
    module = exported_module(agent.actor, LOC, SCALE, SPEC, 1.0)
    scripted = load_policy(export_policy(agent.actor, LOC, SCALE, SPEC, 1.0, tmp_path / "policy.pt"))
    for out in (module(obs), scripted(obs)):
        assert out.shape == (257, 1)
        torch.testing.assert_close(out, expected, rtol=0, atol=1e-5)  # float32 rounding of the affine map


def test_sac_samples_within_the_bounds_and_tunes_its_temperature():
    agent = _sac_agent()
    assert isinstance(agent.noise, NoExploration)
    td = TensorDict({"observation": torch.randn(4096, 3) * 3}, [4096])
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        actions = agent.policy(td)["action"]
    assert float(actions.min()) >= -1.0 and float(actions.max()) <= 1.0 and float(actions.std()) > 0.1
    assert any(p is agent.loss.log_alpha for g in agent.optim.param_groups for p in g["params"])
    assert float(agent.loss.target_entropy) == -1.0  # -dim(action)
    before = float(agent.loss.log_alpha.detach())
    update = make_update(agent, 1.0, compile=False)
    update(*(_batch(64).get(k) for k in TRANSITION_KEYS))
    assert float(agent.loss.log_alpha.detach()) != before
    fixed = _sac_agent(fixed_alpha=True, alpha_init=0.2)
    assert len(fixed.optim.param_groups) == 2 and math.isclose(float(fixed.loss.log_alpha.exp()), 0.2, rel_tol=1e-6)


def test_sac_refuses_another_actor_head():
    from valve_torchrl.agents.builder import ACTORS
    from valve_torchrl.config import ActorConfig

    with pytest.raises(ConfigError, match=r"agent.actor.head must be 'tanh' with algo=sac"):
        ACTORS.get("sac")(SPEC, ActorConfig(head="linear"), 3)


# ------------------------------------------------------------------------------------ CAPS
def test_caps_terms_are_euclidean_distances_of_actions_by_hand():
    """A linear 2-action policy a = M s: every term computed from its definition with plain floats."""
    M = [[1.0, -2.0, 0.5], [0.0, 3.0, 1.0]]
    policy = lambda s: s @ torch.tensor(M).T  # noqa: E731
    s = [[0.1, 0.2, 0.3], [1.0, -1.0, 0.0]]
    s_next = [[0.2, 0.1, 0.3], [1.0, -1.5, 2.0]]
    batch = TensorDict({"observation": torch.tensor(s), ("next", "observation"): torch.tensor(s_next)}, [2])

    def act(x):
        return [sum(m * xi for m, xi in zip(row, x, strict=True)) for row in M]

    def dist(u, v):
        return math.sqrt(sum((a - b) ** 2 for a, b in zip(u, v, strict=True)))

    temporal = 0.7 * sum(dist(act(a), act(b)) for a, b in zip(s, s_next, strict=True)) / 2
    torch.manual_seed(5)
    eps = torch.randn(2, 3).tolist()  # s~ = s + sigma eps, eps ~ N(0, I): the draw the module makes
    perturbed = [[x + 0.05 * e for x, e in zip(row, erow, strict=True)] for row, erow in zip(s, eps, strict=True)]
    spatial = 3.0 * sum(dist(act(a), act(b)) for a, b in zip(s, perturbed, strict=True)) / 2
    torch.manual_seed(5)
    out = CAPSRegularizer(policy, lambda_t=0.7, lambda_s=3.0, sigma_s=0.05)(batch)
    assert set(out) == {"loss_caps_temporal", "loss_caps_spatial"}
    assert math.isclose(float(out["loss_caps_temporal"]), temporal, rel_tol=1e-6)
    assert math.isclose(float(out["loss_caps_spatial"]), spatial, rel_tol=1e-5)
    assert set(CAPSRegularizer(policy, 0.7, 0.0, 0.0)(batch)) == {"loss_caps_temporal"}


def test_caps_distances_are_in_half_travel_units_under_the_identity_map():
    """The same policy in % (identity map: 50 x the affine map's action) gives the same terms."""
    M = torch.tensor([[1.0, -2.0, 0.5]])
    batch = TensorDict({"observation": torch.tensor([[0.1, 0.2, 0.3], [1.0, -1.0, 0.0]]),
                        ("next", "observation"): torch.tensor([[0.2, 0.1, 0.3], [1.0, -1.5, 2.0]])}, [2])
    torch.manual_seed(5)
    affine = CAPSRegularizer(lambda s: s @ M.T, lambda_t=0.7, lambda_s=3.0, sigma_s=0.05)(batch)
    torch.manual_seed(5)
    identity = CAPSRegularizer(lambda s: 50.0 * (s @ M.T), lambda_t=0.7, lambda_s=3.0, sigma_s=0.05,
                               action_scale=50.0)(batch)
    for name in affine:
        torch.testing.assert_close(identity[name], affine[name], rtol=1e-6, atol=0)
    spec = COMMAND_MAPS.get("identity")(True).spec((1,))
    on = make_agent(AgentConfig(caps=CAPSConfig(lambda_t=1.0)), ExplorationConfig(), spec, obs_dim=3)
    assert on.update_phases()[0].forward.caps.action_scale == 50.0  # the builder takes it from the spec


def test_caps_on_the_papers_actor_by_hand():
    """The 3-unit actor, a = tanh(W2 tanh(W1 s + b1) + b2), with the temporal term by hand."""
    actor = make_actor(SPEC, [3], "tanh")
    W1, b1 = [[0.5, -1.0, 0.2], [1.5, 0.3, -0.7], [-0.4, 0.8, 1.1]], [0.1, -0.2, 0.3]
    W2, b2 = [[1.2, -0.6, 0.9]], [0.05]
    lin1, lin2 = actor[0].module[0], actor[0].module[-1]
    with torch.no_grad():
        lin1.weight.copy_(torch.tensor(W1)), lin1.bias.copy_(torch.tensor(b1))
        lin2.weight.copy_(torch.tensor(W2)), lin2.bias.copy_(torch.tensor(b2))

    def act(x):
        h = [math.tanh(sum(w * xi for w, xi in zip(row, x, strict=True)) + b) for row, b in zip(W1, b1, strict=True)]
        return math.tanh(sum(w * hi for w, hi in zip(W2[0], h, strict=True)) + b2[0])

    s, s_next = [[0.2, -0.1, 0.4], [-1.0, 0.5, 0.0]], [[0.3, -0.3, 0.4], [-0.5, 0.5, 0.1]]
    batch = TensorDict({"observation": torch.tensor(s), ("next", "observation"): torch.tensor(s_next)}, [2])
    out = CAPSRegularizer(DeterministicAction(actor), lambda_t=2.0, lambda_s=0.0, sigma_s=0.0)(batch)
    expected = 2.0 * sum(abs(act(a) - act(b)) for a, b in zip(s, s_next, strict=True)) / 2
    # float32 actions (about 6e-8 apart at 0.5) differenced: an absolute tolerance
    assert math.isclose(float(out["loss_caps_temporal"].detach()), expected, rel_tol=0, abs_tol=1e-6)
    out["loss_caps_temporal"].backward()
    assert lin1.weight.grad is not None and float(lin1.weight.grad.abs().sum()) > 0


@pytest.mark.parametrize("algo", [None, TD3AlgoConfig(), SACAlgoConfig()], ids=["ddpg", "td3", "sac"])
def test_caps_off_leaves_the_update_as_it_was_and_on_adds_its_terms(algo):
    off = make_agent(AgentConfig(), ExplorationConfig(), SPEC, algo=algo, obs_dim=3)
    assert not any(n.startswith("loss_caps") for n in off.loss_names)
    if algo is None:
        assert off.phases is None  # DDPG without CAPS: the default phase, the loss module itself
    on = make_agent(AgentConfig(caps=CAPSConfig(lambda_t=1.0, lambda_s=0.5, sigma_s=0.05)), ExplorationConfig(), SPEC,
                    algo=algo, obs_dim=3)
    assert on.loss_names[-2:] == ("loss_caps_temporal", "loss_caps_spatial")
    actor_phase = next(p for p in on.update_phases() if "loss_actor" in p.loss_names)
    assert actor_phase.loss_names[-2:] == ("loss_caps_temporal", "loss_caps_spatial")
    losses = make_update(on, 1.0, compile=False)(*(_batch(64).get(k) for k in TRANSITION_KEYS))
    assert all(float(v) > 0 for v in losses[-2:] if v is not None)
