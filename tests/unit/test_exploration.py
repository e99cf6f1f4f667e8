"""Exploration noise in MATLAB's form on TorchRL's modules (SPEC section 2)."""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from valve_torchrl.agents.ddpg import GeometricOU, make_exploration
from valve_torchrl.envs.valve_env import ValveEnv

SPEC = Bounded(-1.0, 1.0, shape=(1,))


def test_sigma_in_action_units():
    env = ValveEnv(batch_size=[1])
    _, noise = make_exploration(torch.nn.Identity(), env.action_spec_unbatched, "ou", sigma_pct=1.5, decay=1e-5)
    # 1.5 % of the 100 % travel is 0.03 of the [-1, 1] action range.
    assert math.isclose(noise.ou.sigma, 0.03)


@pytest.mark.parametrize("kind", ["ou", "gaussian"])
def test_geometric_decay_is_exact_and_half_life_matches(kind):
    _, noise = make_exploration(torch.nn.Identity(), SPEC, kind, sigma_pct=1.5, decay=1e-5)
    half = math.log(0.5) / math.log(1 - 1e-5)  # 69,314.4 steps (SPEC: about 69,315)
    assert math.isclose(noise.half_life(), half, rel_tol=1e-9)
    assert math.isclose(half, 69314.4, rel_tol=1e-6)
    for _ in range(700):  # many small steps, as the training loop does (700 x 99 = 69,300)
        noise.step(99)
    noise.step(15)
    expected = (1 - 1e-5) ** 69315
    np.testing.assert_allclose(float(noise.noise_scale), expected, rtol=1e-7)
    assert abs(float(noise.noise_scale) - 0.5) < 1e-5


def test_ou_autocorrelation_and_variance_match_theta():
    torch.manual_seed(0)
    theta, sigma, n_env, n_steps = 0.15, 0.03, 4000, 160
    noise = GeometricOU(SPEC, sigma=sigma, theta=theta, dt=1.0, decay=0.0)
    td = TensorDict({"action": torch.zeros(n_env, 1), "is_init": torch.zeros(n_env, 1, dtype=torch.bool)}, [n_env])
    xs = []
    for _ in range(n_steps):
        td["action"] = torch.zeros(n_env, 1)
        td = noise(td)
        xs.append(td["action"][:, 0].clone())
    x = torch.stack(xs, 1)[:, 60:].double()  # discard the transient from n_0 = 0
    lag1 = (x[:, 1:] * x[:, :-1]).mean() / (x * x).mean()
    # n_{k+1} = (1 - theta) n_k + sigma w_k: lag-1 correlation 1 - theta, variance sigma^2/(1-(1-theta)^2)
    assert abs(float(lag1) - (1 - theta)) < 0.01
    var = sigma**2 / (1 - (1 - theta) ** 2)
    assert abs(float(x.var()) / var - 1) < 0.03


def test_noise_state_survives_a_state_dict_round_trip():
    a = GeometricOU(SPEC, sigma=0.03, theta=0.15, dt=1.0, decay=1e-5)
    a.step(12345)
    b = GeometricOU(SPEC, sigma=0.03, theta=0.15, dt=1.0, decay=1e-5)
    b.load_state_dict(a.state_dict())
    assert int(b.decay_steps) == 12345 and float(b.noise_scale) == float(a.noise_scale)
    b.step(5)
    a.step(5)
    assert float(b.noise_scale) == float(a.noise_scale)
