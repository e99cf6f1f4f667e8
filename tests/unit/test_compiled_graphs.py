"""Compiled graphs are not reused across runs whose compiled Python constants differ.

With tensor guards only (the fast path), Dynamo reuses a graph compiled for another closure of the
same function without checking its Python constants: the CAPS screen of 2026-12-16 trained its
``agent.caps.lambda_t=100`` jobs with the weight of the first job of their joblib worker (10).
"""

import pytest
import torch

from valve_torchrl.agents import builder
from valve_torchrl.agents.builder import compiled, forget_graphs_unless


@pytest.fixture
def fresh_caches():
    torch.compiler.reset()
    builder._GRAPHS_OF[0] = None
    yield
    torch.compiler.reset()
    builder._GRAPHS_OF[0] = None


def _scaled_by(weight: float, role=None):
    def forward(x):  # one code object for every weight, as the update's forward for every run
        return weight * x

    return compiled(forward, True, tensor_guards=True, cpp_wrapper=False, role=role)


def test_a_run_with_other_constants_compiles_its_own_graph(fresh_caches):
    x = torch.ones(3)
    assert not forget_graphs_unless("weight 2")
    assert torch.equal(_scaled_by(2.0)(x), 2 * x)
    # The hazard itself: without clearing, the weight-3 closure runs the weight-2 graph.
    assert torch.equal(_scaled_by(3.0)(x), 2 * x)
    assert forget_graphs_unless("weight 3")  # another run's configuration: cleared
    assert torch.equal(_scaled_by(3.0)(x), 3 * x)
    assert not forget_graphs_unless("weight 3")  # the same configuration keeps its graphs


def test_the_graph_signature_tells_apart_what_the_graphs_compute(app_cfg):
    base = ["curriculum=graded", "agent.caps.lambda_t=10"]

    def signature(*over):
        return app_cfg("train", [*base, *over]).graph_signature

    assert signature("seed=0") == signature("seed=3") == signature("seed=0", "train.progress=false", "resume=true")
    assert signature("agent.caps.lambda_t=100") != signature()
    assert signature("agent.gamma=0.99") != signature()
    assert signature("train.agents=2") != signature()


def test_two_roles_of_one_function_keep_their_own_graphs(fresh_caches):
    """An update's phases (TD3: critic, then actor) are closures of one function on tensors of the
    same shapes: each role compiles and keeps its own graph, in one run, without any clearing (until
    roles, TD3's compiled actor phase ran the critic phase's graph)."""
    x = torch.ones(3)
    critic, actor = _scaled_by(2.0, role="critic"), _scaled_by(3.0, role="actor")
    for _ in range(2):  # and again, each from its own cache entry
        assert torch.equal(critic(x), 2 * x)
        assert torch.equal(actor(x), 3 * x)
    assert torch.equal(_scaled_by(5.0, role="critic")(x), 2 * x)  # a role is still one graph (forget_graphs_unless)


@pytest.mark.slow  # compiling TD3's two phases: about 15 s
def test_compiled_td3_steps_its_actor_once_per_actor_phase(fresh_caches):
    """TD3 with agent.compile=true, policy_delay=1, 3 updates: the actor phase ran its own graph, so
    each network's Adam took one step per update (the bug: the critics took 6, the actor none)."""
    from tensordict import TensorDict

    from valve_torchrl.agents.builder import TRANSITION_KEYS, make_agent, make_update
    from valve_torchrl.config import AgentConfig, ExplorationConfig
    from valve_torchrl.config.schemas import TD3AlgoConfig
    from valve_torchrl.envs.valve_env import ValveEnv

    torch.manual_seed(0)
    spec = ValveEnv(batch_size=[1]).action_spec_unbatched
    agent = make_agent(AgentConfig(), ExplorationConfig(), spec, algo=TD3AlgoConfig(policy_delay=1))
    before = [p.detach().clone() for p in agent.param_groups[0] if p.requires_grad]
    update = make_update(agent, 1.0, compile=True)
    g = torch.Generator().manual_seed(1)
    batch = TensorDict({"observation": torch.randn(64, 3, generator=g), "action": torch.rand(64, 1, generator=g),
                        ("next", "observation"): torch.randn(64, 3, generator=g),
                        ("next", "reward"): torch.randn(64, 1, generator=g),
                        ("next", "done"): torch.zeros(64, 1, dtype=torch.bool),
                        ("next", "terminated"): torch.zeros(64, 1, dtype=torch.bool)}, [64])
    for _ in range(3):
        update(*(batch.get(k) for k in TRANSITION_KEYS))
    trained = [[p for p in group if p.requires_grad] for group in agent.param_groups]  # not TanhModule's bounds
    assert all(trained)
    assert [float(agent.optim.state[p]["step"]) for group in trained for p in group] == [3.0] * sum(map(len, trained))
    assert all(not torch.equal(a, p) for a, p in zip(before, trained[0], strict=True))
