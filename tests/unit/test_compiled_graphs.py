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


def _scaled_by(weight: float):
    def forward(x):  # one code object for every weight, as the update's forward for every run
        return weight * x

    return compiled(forward, True, tensor_guards=True, cpp_wrapper=False)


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
