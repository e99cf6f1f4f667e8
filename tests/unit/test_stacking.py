"""N agents stacked into one (``agents.stacking``) against N agents updated alone.

The reference of every test is the separate agent: built by ``make_agent`` from its own seed and
updated by ``make_update`` on its own batches, as a single run does. The stack must give each
agent exactly that (``per_agent`` products), with its own clipping threshold, its own Adam step
count, and no change at all on the updates it sits out.
"""

import dataclasses

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from valve_torchrl.agents.builder import DDPG_KEYS, make_agent, make_update
from valve_torchrl.agents.stacking import (
    AgentLinear,
    AgentsPolicy,
    drawing_from,
    make_agents_update,
    stack_agents,
)
from valve_torchrl.config import AgentConfig, CAPSConfig, ConfigError, ExplorationConfig
from valve_torchrl.envs.valve_env import ValveEnv
from valve_torchrl.training.plan import agent_points

SPEC = ValveEnv(batch_size=[1]).action_spec_unbatched
SEEDS = (3, 4, 5)
# Learning rates large enough that the small threshold clips every step (clipping must bite)
CFG = AgentConfig(lr_actor=1e-2, lr_critic=1e-1)
CLIPS = (1.0, 0.05, 1.0)
# Which agents take update k: agent 2 sits out updates 1 and 3, agent 0 update 2
ACTIVE = ((1, 1, 1), (1, 1, 0), (0, 1, 1), (1, 1, 0), (1, 1, 1))


def _agent(seed: int, fast: bool):
    torch.manual_seed(seed)
    return make_agent(CFG, ExplorationConfig(), SPEC, fast_path=fast)


def _batch(agent: int, k: int, n: int = 32) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(1000 * agent + k)
    td = TensorDict({
        "observation": torch.randn(n, 3, generator=g), "action": torch.rand(n, 1, generator=g) * 2 - 1,
        ("next", "observation"): torch.randn(n, 3, generator=g), ("next", "reward"): torch.randn(n, 1, generator=g),
        ("next", "done"): torch.zeros(n, 1, dtype=torch.bool), ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
    }, [n])
    return [td.get(key) for key in DDPG_KEYS]


def _flat(agent) -> torch.Tensor:
    return torch.cat([t.detach().flatten() for t in agent.loss.state_dict().values()])


def _separate(fast: bool):
    """Each agent alone: its own update on its own active steps; its parameters and losses."""
    out = []
    for i, seed in enumerate(SEEDS):
        agent = _agent(seed, fast)
        update = make_update(agent, CLIPS[i], compile=False)
        losses = [torch.stack(update(*_batch(i, k))) for k, row in enumerate(ACTIVE) if row[i]]
        out.append((agent, torch.stack(losses)))
    return out


def _stacked(fast: bool, matmul: str = "per_agent"):
    agents = [_agent(seed, fast) for seed in SEEDS]
    stack = stack_agents(agents, matmul)
    update = make_agents_update(stack, CLIPS, compile=False)
    return stack, [torch.stack(x) for x in _run_rows(update)]


def _run_rows(update) -> list[list[torch.Tensor]]:
    """The stacked ``update`` over ACTIVE's rows: per agent, the losses of each update it took."""
    losses = [[] for _ in SEEDS]
    for k, row in enumerate(ACTIVE):
        tensors = [torch.stack(parts) for parts in zip(*(_batch(i, k) for i in range(len(SEEDS))), strict=True)]
        out = update(torch.tensor(row, dtype=torch.bool), *tensors)
        for i, on in enumerate(row):
            if on:
                losses[i].append(torch.stack([o[i] for o in out]))
    return losses


@pytest.mark.parametrize("fast", [True, False])
def test_each_stacked_agent_is_its_separate_agent_bit_for_bit(fast):
    reference = _separate(fast)
    stack, losses = _stacked(fast)
    for i, (agent, ref_losses) in enumerate(reference):
        torch.testing.assert_close(_flat(stack.agents[i]), _flat(agent), rtol=0, atol=0, msg=f"agent {i}")
        torch.testing.assert_close(losses[i], ref_losses, rtol=0, atol=0, msg=f"agent {i} losses")
        # Its own Adam: its moments and its own number of steps (the updates it took)
        ref_state, state = agent.optim.state_dict()["state"], stack.agents[i].optim.state_dict()["state"]
        assert [float(s["step"]) for s in state.values()] == [float(sum(r[i] for r in ACTIVE))] * len(ref_state)
        for key in ref_state:
            for name in ("exp_avg", "exp_avg_sq"):
                torch.testing.assert_close(state[key][name], ref_state[key][name], rtol=0, atol=0)
        # Its checkpoint entries are standalone tensors (a view would save every agent's storage)
        saved = stack.state_dict(i)["loss"]
        assert all(t.untyped_storage().nbytes() == t.numel() * t.element_size() for t in saved.values())
        # ... its Adam state too: the step counts view one (N, P) tensor in the stack, not in the file
        steps = [s["step"] for s in stack.state_dict(i)["optim"]["state"].values()]
        assert all(t.untyped_storage().nbytes() == t.element_size() and t.dim() == 0 for t in steps)


def test_the_small_threshold_clips_only_its_own_agent():
    """Agent 1 (threshold 0.05) differs from an agent of its seed clipped at 1.0; agents 0 and 2
    are unaffected by its threshold (their results are their separate runs' above)."""
    stack, _ = _stacked(True)
    loose = _agent(SEEDS[1], True)
    update = make_update(loose, 1.0, compile=False)
    for k, row in enumerate(ACTIVE):
        if row[1]:
            update(*_batch(1, k))
    assert not torch.equal(_flat(stack.agents[1]), _flat(loose))


def test_an_agent_that_sits_out_every_update_is_unchanged():
    agents = [_agent(seed, True) for seed in SEEDS]
    before = [_flat(a).clone() for a in agents]
    stack = stack_agents(agents)
    update = make_agents_update(stack, CLIPS, compile=False)
    for k in range(3):
        tensors = [torch.stack(parts) for parts in zip(*(_batch(i, k) for i in range(3)), strict=True)]
        update(torch.tensor([True, False, True]), *tensors)
    torch.testing.assert_close(_flat(stack.agents[1]), before[1], rtol=0, atol=0)
    assert stack.agents[1].optim.state_dict()["state"] == {}
    assert not torch.equal(_flat(stack.agents[0]), before[0])


def test_batched_products_match_within_rounding_over_the_first_updates():
    """``agents_matmul=batched`` rounds differently (module doc); after 5 updates the parameters
    agree to float32 rounding amplified by a few steps, not more."""
    reference = _separate(True)
    stack, _ = _stacked(True, "batched")
    for i, (agent, _) in enumerate(reference):
        torch.testing.assert_close(_flat(stack.agents[i]), _flat(agent), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("matmul", ["per_agent", "batched"])
def test_agent_linear_is_each_agents_own_layer(matmul):
    torch.manual_seed(0)
    layers = [torch.nn.Linear(5, 7) for _ in range(4)]
    x = torch.randn(4, 2, 64, 5)
    out = AgentLinear(layers, matmul)(x)
    for i, layer in enumerate(layers):
        ref = F.linear(x[i], layer.weight, layer.bias)
        if matmul == "per_agent":
            assert torch.equal(out[i], ref)
        else:
            torch.testing.assert_close(out[i], ref, rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="agents_matmul"):
        AgentLinear(layers, "nope")
    with pytest.raises(ValueError, match="differ in shape"):
        AgentLinear([torch.nn.Linear(5, 7), torch.nn.Linear(5, 6)])


def test_a_stream_draws_what_the_global_rng_would_and_puts_it_back():
    torch.manual_seed(7)
    expected = torch.randn(5)
    torch.manual_seed(7)
    stream = torch.Generator()
    stream.set_state(torch.get_rng_state())
    torch.manual_seed(123)
    outside = torch.get_rng_state()
    with drawing_from(stream):
        first = torch.randn(3)
    assert torch.equal(torch.get_rng_state(), outside)  # the global RNG is as it was
    with drawing_from(stream):
        rest = torch.randn(2)
    assert torch.equal(torch.cat([first, rest]), expected)


def test_the_agents_policy_acts_on_each_agents_slice_with_its_own_noise():
    envs = 3
    agents = [_agent(seed, True) for seed in SEEDS]
    streams = [torch.Generator().manual_seed(seed) for seed in SEEDS]
    obs = torch.randn(len(SEEDS) * envs, 3)
    out = AgentsPolicy([a.policy for a in agents], streams, envs)(TensorDict({"observation": obs}, [obs.shape[0]]))
    for i, seed in enumerate(SEEDS):
        alone = _agent(seed, True)
        torch.manual_seed(seed)
        ref = alone.policy(TensorDict({"observation": obs[i * envs:(i + 1) * envs]}, [envs]))
        assert torch.equal(out["action"][i * envs:(i + 1) * envs], ref["action"])


def test_agent_points_seeds_and_axes():
    assert agent_points(3, {}, 5) == [{"seed": 5}, {"seed": 6}, {"seed": 7}]
    points = agent_points(2, {"reward.scale": [1.0, 10.0], "agent.gamma": [0.9, 0.99]}, 0)
    assert points == [{"reward.scale": 1.0, "agent.gamma": 0.9, "seed": 0},
                      {"reward.scale": 1.0, "agent.gamma": 0.9, "seed": 1},
                      {"reward.scale": 10.0, "agent.gamma": 0.99, "seed": 0},
                      {"reward.scale": 10.0, "agent.gamma": 0.99, "seed": 1}]


@pytest.mark.parametrize(("agents", "axes", "match"), [
    (0, {}, "train.agents"),
    (2.5, {}, "train.agents"),
    (2, {"agent.actor.hidden": [[3], [5]]}, "agent.actor.hidden"),
    (2, {"reward.scale": [1.0, 2.0], "agent.gamma": [0.9]}, "same number"),
    (2, {"reward.scale": []}, "same number"),
    (2, {"reward.scale": ["high", "low"]}, "train.axes.reward.scale"),
    (2, {"reward.scale": 10.0}, "train.axes.reward.scale"),
])
def test_agent_points_refuses_a_bad_request_naming_the_key(agents, axes, match):
    with pytest.raises(ConfigError, match=match):
        agent_points(agents, axes, 0)


def test_a_network_without_declared_roles_cannot_be_stacked():
    agent = dataclasses.replace(_agent(0, True), networks={}, loss_factory=None)
    with pytest.raises(ValueError, match="cannot be stacked"):
        stack_agents([agent, agent])


# CAPS's terms in the stacked actor loss: the spatial term draws from each agent's own stream
CAPS = dataclasses.replace(CFG, caps=CAPSConfig(lambda_t=0.5, lambda_s=0.5, sigma_s=0.04))


def _caps_agent(seed: int):
    torch.manual_seed(seed)
    return make_agent(CAPS, ExplorationConfig(), SPEC, fast_path=True)


def test_caps_terms_stack_each_agent_with_its_own_draws():
    """Each agent with both CAPS terms, stacked, is its separate agent: parameters, the four losses,
    and its stream ends where its separate run's global RNG ends (the spatial draws, from its own
    stream, only on the updates it takes). Eager: compiled, Inductor fuses the norms' backward over
    ``(N, B)`` otherwise than over ``(B,)`` (measured: 4e-9 on a parameter after 5 updates), so
    ``training.agents`` refuses CAPS with ``agent.compile=true``."""
    compile = False
    reference = []
    for i, seed in enumerate(SEEDS):
        torch._dynamo.reset()
        agent = _caps_agent(seed)
        update = make_update(agent, CLIPS[i], compile=compile)
        losses = [torch.stack(update(*_batch(i, k))) for k, row in enumerate(ACTIVE) if row[i]]
        reference.append((agent, torch.stack(losses), torch.get_rng_state()))
    torch._dynamo.reset()
    agents, streams = [], []
    for seed in SEEDS:
        agents.append(_caps_agent(seed))
        streams.append(torch.Generator())
        streams[-1].set_state(torch.get_rng_state())  # as training.agents._stream starts it
    stack = stack_agents(agents)
    assert stack.loss_names == ("loss_actor", "loss_value", "loss_caps_temporal", "loss_caps_spatial")
    update = make_agents_update(stack, CLIPS, compile=compile, streams=streams)
    losses = _run_rows(update)
    for i, (agent, ref_losses, rng) in enumerate(reference):
        torch.testing.assert_close(_flat(stack.agents[i]), _flat(agent), rtol=0, atol=0, msg=f"agent {i}")
        torch.testing.assert_close(torch.stack(losses[i]), ref_losses, rtol=0, atol=0, msg=f"agent {i} losses")
        assert torch.equal(streams[i].get_state(), rng), f"agent {i}: its stream drew what its separate run drew"
    # The terms are on and each agent's own: the spatial draws differ between agents
    assert all(float(ref[1][:, 3].min()) > 0 for ref in reference)
    with pytest.raises(ValueError, match="streams"):
        make_agents_update(stack, CLIPS, compile=False)
