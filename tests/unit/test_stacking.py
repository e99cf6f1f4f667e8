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
from valve_torchrl.agents.sac import SAC_NOISE_KEY, make_sac_loss
from valve_torchrl.agents.stacking import (
    AgentLinear,
    AgentsPolicy,
    drawing_from,
    make_agents_update,
    stack_agents,
)
from valve_torchrl.agents.td3 import TARGET_NOISE_KEY
from valve_torchrl.config import AgentConfig, CAPSConfig, ConfigError, ExplorationConfig
from valve_torchrl.config.schemas import SACAlgoConfig, TD3AlgoConfig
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
        out, ran = update(torch.tensor(row, dtype=torch.bool), *tensors)
        for i, on in enumerate(row):
            assert ran[:, i].tolist() == [bool(on)] * len(out)  # one phase: every loss, for the agents taking it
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


# TD3 stacked: two critics (TD3Loss's ensemble dim first, the agents' second), the smoothing noise
# from each agent's stream, the actor phase on every policy_delay-th update of each agent's own count
TD3 = TD3AlgoConfig(policy_delay=2)
FIRST_UPDATES = (0, 1, 0)  # agent 1 resumes after one update: its actor phase falls on other updates


def _td3_agent(seed: int, fast: bool):
    torch.manual_seed(seed)
    return make_agent(CFG, ExplorationConfig(), SPEC, fast_path=fast, algo=TD3)


def _run_separate(make, fast: bool, compile: bool = False, first_updates=(0, 0, 0)):
    """Each agent alone (make_update, the global RNG): per update it took, its losses (None where a
    phase did not run), and where its RNG ended."""
    out = []
    for i, seed in enumerate(SEEDS):
        torch._dynamo.reset()
        agent = make(seed, fast)
        update = make_update(agent, CLIPS[i], compile=compile, first_update=first_updates[i])
        losses = [update(*_batch(i, k)) for k, row in enumerate(ACTIVE) if row[i]]
        out.append((agent, losses, torch.get_rng_state()))
    return out


def _run_stacked(make, fast: bool, compile: bool = False, first_updates=(0, 0, 0)):
    torch._dynamo.reset()
    agents, streams = [], []
    for seed in SEEDS:
        agents.append(make(seed, fast))
        streams.append(torch.Generator())
        streams[-1].set_state(torch.get_rng_state())  # as training.agents._stream starts it
    stack = stack_agents(agents)
    update = make_agents_update(stack, CLIPS, compile=compile, streams=streams, first_updates=first_updates)
    losses = [[] for _ in SEEDS]
    for k, row in enumerate(ACTIVE):
        tensors = [torch.stack(parts) for parts in zip(*(_batch(i, k) for i in range(len(SEEDS))), strict=True)]
        out, ran = update(torch.tensor(row, dtype=torch.bool), *tensors)
        for i, on in enumerate(row):
            if on:
                losses[i].append(tuple(o[i] if ran[j, i] else None for j, o in enumerate(out)))
            else:
                assert not ran[:, i].any()
    return stack, streams, losses


def _assert_td3_equal(reference, stack, streams, losses):
    for i, (agent, ref_losses, rng) in enumerate(reference):
        torch.testing.assert_close(_flat(stack.agents[i]), _flat(agent), rtol=0, atol=0, msg=f"agent {i}")
        assert len(losses[i]) == len(ref_losses)
        for mine, theirs in zip(losses[i], ref_losses, strict=True):
            assert [m is None for m in mine] == [t is None for t in theirs]
            for m, t in zip(mine, theirs, strict=True):
                if t is not None:
                    assert torch.equal(m, t), f"agent {i}"
        ref_state, state = agent.optim.state_dict()["state"], stack.agents[i].optim.state_dict()["state"]
        assert set(state) == set(ref_state)
        for key in ref_state:
            assert float(state[key]["step"]) == float(ref_state[key]["step"])
            for name in ("exp_avg", "exp_avg_sq"):
                torch.testing.assert_close(state[key][name], ref_state[key][name], rtol=0, atol=0)
        assert torch.equal(streams[i].get_state(), rng), f"agent {i}: its stream drew what its separate run drew"


@pytest.mark.parametrize("fast", [True, False])
def test_each_stacked_td3_agent_is_its_separate_agent_bit_for_bit(fast):
    reference = _run_separate(_td3_agent, fast, first_updates=FIRST_UPDATES)
    stack, streams, losses = _run_stacked(_td3_agent, fast, first_updates=FIRST_UPDATES)
    _assert_td3_equal(reference, stack, streams, losses)
    # The delay ran on each agent's own count: the actor phase ran on some updates only
    for i, (_, ref_losses, _) in enumerate(reference):
        actor = [lo[0] is not None for lo in ref_losses]
        assert any(actor) and not all(actor), f"agent {i}"
    # The critics' stacked parameters: (2 critics, N agents, ...), each agent's (2, ...) slice contiguous
    key = next(k for k in stack.loss.state_dict() if k.startswith("qvalue_network_params."))
    stacked = stack.loss.state_dict(keep_vars=True)[key]
    assert stacked.shape[:2] == (2, len(SEEDS)) and stack.agent_dim(stacked) == 1
    mine = stack.agents[1].loss.state_dict(keep_vars=True)[key]
    assert mine.is_contiguous() and mine.data_ptr() == stacked.data[:, 1].data_ptr()


def test_the_stacked_td3_loss_is_td3loss_on_the_noise_it_draws():
    """StackedTD3Loss.value_loss (the copy with the noise given) against TorchRL's TD3Loss.value_loss
    on the same draw: loss and every metadata tensor equal."""
    agent = _td3_agent(0, True)
    stacked, _ = agent.loss_factory(agent.networks)
    batch = TensorDict(dict(zip(DDPG_KEYS, _batch(0, 0), strict=True)), [32])
    torch.manual_seed(11)
    ref_loss, ref_meta = agent.loss.value_loss(batch)
    torch.manual_seed(11)
    batch.set(TARGET_NOISE_KEY, torch.randn_like(batch.get("action")))
    loss, meta = stacked.value_loss(batch)
    assert torch.equal(loss, ref_loss)
    assert set(meta) == set(ref_meta) and all(torch.equal(meta[k], ref_meta[k]) for k in meta)
    batch.set(TARGET_NOISE_KEY, torch.full_like(batch.get("action"), 5.0))  # clipped at noise_clip: another target
    assert not torch.equal(stacked.value_loss(batch)[0], ref_loss)


@pytest.mark.slow  # compiling two phases, separate and stacked: about 35 s
def test_compiled_td3_agents_stacked_are_their_compiled_separate_agents():
    """agent.compile=true: each stacked agent's phases, and its smoothing noise drawn by a compiled
    draw from its stream (Inductor's generator, as its separate run's compiled critic phase draws
    it), against its compiled separate agent, bit for bit. The separate agents' actors step (the
    phases compile one graph each: ``agents.builder.compiled``'s ``role``)."""
    reference = _run_separate(_td3_agent, True, compile=True, first_updates=FIRST_UPDATES)
    stack, streams, losses = _run_stacked(_td3_agent, True, compile=True, first_updates=FIRST_UPDATES)
    _assert_td3_equal(reference, stack, streams, losses)
    for i, seed in enumerate(SEEDS):
        untrained = _td3_agent(seed, True)
        moved = [not torch.equal(a, b) for a, b in zip(reference[i][0].param_groups[0], untrained.param_groups[0],
                                                         strict=True) if a.requires_grad]  # not TanhModule's bounds
        assert moved and all(moved), f"agent {i}: the compiled actor phase stepped the actor"


# SAC stacked: one log alpha per agent (its own Adam group, not clipped), the two reparameterisation
# draws of each update from each agent's stream (the target's, then the actor's)
SAC = SACAlgoConfig()


def _sac_agent(seed: int, fast: bool):
    torch.manual_seed(seed)
    return make_agent(CFG, ExplorationConfig(kind="none"), SPEC, fast_path=fast, algo=SAC)


@pytest.mark.parametrize("fast", [True, False])
def test_each_stacked_sac_agent_is_its_separate_agent_bit_for_bit(fast):
    reference = _run_separate(_sac_agent, fast)
    stack, streams, losses = _run_stacked(_sac_agent, fast)
    _assert_td3_equal(reference, stack, streams, losses)
    # Its own temperature: log alpha moved, by its own Adam group (not clipped), differently per agent
    alphas = [float(a.loss.log_alpha) for a in stack.agents]
    assert all(a != 0.0 for a in alphas) and len(set(alphas)) == len(alphas)
    assert stack.clip_of == [0, 1, None]


def test_stacked_sac_agents_with_a_fixed_alpha_are_their_separate_agents():
    """algo.fixed_alpha=true: log alpha a buffer (no Adam group), each agent's view of the (N,) stack."""
    def make(seed, fast):
        torch.manual_seed(seed)
        return make_agent(CFG, ExplorationConfig(kind="none"), SPEC, fast_path=fast,
                          algo=dataclasses.replace(SAC, fixed_alpha=True, alpha_init=0.2))

    reference = _run_separate(make, True)
    stack, streams, losses = _run_stacked(make, True)
    _assert_td3_equal(reference, stack, streams, losses)
    assert len(stack.groups) == 2 and [float(a.loss.log_alpha.exp()) for a in stack.agents] == pytest.approx([0.2] * 3)


def test_the_stacked_sac_loss_is_sacloss_on_the_draws_it_makes():
    """StackedSACLoss with its GivenNoiseTanhNormal actor (the copies with the draws given, one alpha
    per agent) against TorchRL's SACLoss on the same two draws: every loss equal, per sample."""
    agent = _sac_agent(0, True)
    stacked, _ = stack_agents([agent]).loss, None
    batch = TensorDict(dict(zip(DDPG_KEYS, _batch(0, 0), strict=True)), [32])
    reference = make_sac_loss(agent.actor, [agent.networks["critic0"], agent.networks["critic1"]], SPEC, 0.99, 0.005,
                              alpha_init=0.5, fixed_alpha=False, target_entropy=None, reduction="none")[0]
    reference.load_state_dict({k: v for k, v in agent.loss.state_dict().items() if k != "log_alpha"}, strict=False)
    with torch.no_grad():
        stacked.log_alpha.fill_(float(reference.log_alpha))
    torch.manual_seed(11)
    ref = reference(batch.clone())
    torch.manual_seed(11)
    draws = _two_standard_normals(batch.get("action"))
    mine = stacked(TensorDict({**{k: batch.get(k)[None] for k in DDPG_KEYS}, ("next", SAC_NOISE_KEY): draws[0][None],
                               SAC_NOISE_KEY: draws[1][None]}, [1, 32]))
    for name in ("loss_actor", "loss_qvalue", "loss_alpha"):
        assert torch.equal(mine[name][0], ref[name]), name


def _two_standard_normals(action):
    return torch.empty_like(action).normal_(), torch.empty_like(action).normal_()
