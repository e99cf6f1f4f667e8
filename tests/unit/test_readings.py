"""The two readings of the paper (issue 14, README "Two readings of the paper"): each switch alone.

The references are computed here from the formulas, never by the code under test:

- the author's valve is a literal transcription of his Stateflow MATLAB function ``fcn(fD, fS,
  uk, xkp)`` (the lead's reading of ``sm_DDPG_Training_Circuit.slx``), and the loop is the
  step-by-step recursion ``y[n+1] = a y[n] + k (1 - a) x[n-m]`` (SPEC's exact ZOH at a delay
  that is a whole number of steps);
- the output-bias reset is ``y = bias + k x1 (1 - exp(-(t - L)/T))`` for a valve that slips once
  to ``x1`` at ``t = 0``, checked against python-control's step response as well;
- the stop, the rewards, the Euler integral and the selection rule are worked by hand.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import Bounded, Unbounded
from torchrl.envs import InitTracker, TransformedEnv
from torchrl.envs.utils import check_env_specs

from valve_torchrl.agents.ddpg import make_actor, make_exploration
from valve_torchrl.agents.export import ExportedPolicy, exported_module
from valve_torchrl.config import ConfigError, EnvConfig, RewardConfig
from valve_torchrl.controllers.base import HeldCommand
from valve_torchrl.controllers.policy import (
    EulerPolicyController,
    PolicyController,
    declared,
    policy_controller,
)
from valve_torchrl.envs import ValveEnv
from valve_torchrl.envs.rewards import reward
from valve_torchrl.envs.transforms import make_env
from valve_torchrl.plant.loop import LoopEngine, Plant
from valve_torchrl.plant.signals import Disturbances, Waveform
from valve_torchrl.plant.valve import slips, stiction_step
from valve_torchrl.simulation import simulate
from valve_torchrl.training.keep import KeptAgent, first_reaching, running_mean

K, T = 3.8163, 156.46
FS, FD = 8.4, 3.524
F64 = torch.float64

#: The author's reading of every env switch (``conf/reading/train/author_code.yaml``).
AUTHOR_ENV = dict(reset="output_bias", command_map="identity", valve_clip=False, valve_boundary="zero",
                  error_integral="euler")
AUTHOR_REWARD = RewardConfig(kind="hybrid_max", max_flow=120.0, stop_at_min=False, penalty_adds=True)


def authors_fcn(fD: float, fS: float, uk: float, xkp: float) -> float:
    """The author's valve function, transcribed: no clip, and 0 where no branch holds (|e| == fS)."""
    t_xk = 0.0
    if uk - xkp > fS:
        t_xk = uk - fD
    elif uk - xkp < -fS:
        t_xk = uk + fD
    elif abs(uk - xkp) < fS:
        t_xk = xkp
    return t_xk


# ----------------------------------------------------------------------------- the valve
def test_unclipped_valve_with_the_zero_boundary_is_the_authors_function():
    # fS = 8.5 and fD = 3.5 are exact in binary, so x +- fS lands exactly on the boundary.
    fs, fd = 8.5, 3.5
    xs = [-30.0, -8.5, 0.0, 10.0, 50.0, 95.0, 130.0]
    offsets = [-60.0, -8.5, -8.0, 0.0, 4.0, 8.5, 9.0, 70.0]
    pairs = [(x, x + d) for x in xs for d in offsets]
    x_prev = torch.tensor([p[0] for p in pairs], dtype=F64)
    u = torch.tensor([p[1] for p in pairs], dtype=F64)
    got = stiction_step(x_prev, u, fs, fd, clip=False, boundary="zero")
    expected = torch.tensor([authors_fcn(fd, fs, uk, xkp) for xkp, uk in pairs], dtype=F64)
    assert torch.equal(got, expected)
    assert bool((got < 0).any()) and bool((got > 100).any())  # no clip either way
    # slips() never misses a move: the engine commits its chunks at its first True.
    moved = got != x_prev
    assert bool(slips(x_prev, u, fs, clip=False, boundary="zero")[moved].all())


@pytest.mark.parametrize(("x_prev", "u", "clip", "boundary", "expected"), [
    (80.0, 150.0, False, "stick", 150.0 - FD),  # no clip: 150 % is commanded as it is
    (95.0, 150.0, False, "stick", 150.0 - FD),  # (clipped, e = 5 <= fS would stick at 95)
    (10.0, -30.0, False, "stick", -30.0 + FD),  # a negative position
    (10.0, 18.5, True, "zero", 0.0),  # e == fS exactly (8.5 in the table below): position 0
    (10.0, 18.5, True, "stick", 10.0),  # the paper's reading: the boundary sticks
    (10.0, 1.5, False, "zero", 0.0),  # e == -fS exactly
])
def test_valve_readings_truth_table(x_prev, u, clip, boundary, expected):
    fs = 8.5 if u in (18.5, 1.5) else FS
    x = stiction_step(torch.tensor([x_prev], dtype=F64), torch.tensor([u], dtype=F64), fs, FD, clip=clip,
                      boundary=boundary)
    torch.testing.assert_close(x, torch.tensor([expected], dtype=F64), rtol=0, atol=1e-12)


def test_engine_runs_the_authors_valve_exactly_even_where_it_jumps_to_zero_inside_a_hold():
    """Held commands at Ts = 1 s on the unclipped, zero-boundary valve against the step-by-step
    recursion. With fD == fS = 4 a slip lands exactly on the boundary: the valve then alternates
    between 0 and u - fD at every simulator step of the hold (the author's function, stepped at h),
    so the engine may not take the hold as stuck."""
    h, L, fs = 0.1, 0.5, 4.0
    m = 5
    a = math.exp(-h / T)
    commands = [20.0, 20.0, -30.0, 150.0, 150.0, 60.0, 61.0, 3.0]
    y0 = 38.163  # at rest: x0 = y0 / k = 10
    plant = Plant.build("foptd", K, T, L, fs, fs, h, 1, clip=False, boundary="zero")
    ctrl = HeldCommand(1.0)
    eng = LoopEngine(plant, ctrl, h)
    eng.reset(torch.tensor([y0], dtype=F64), torch.tensor([50.0], dtype=F64))
    ys, xs = [], []
    for c in commands:
        ctrl.command = torch.tensor([c], dtype=F64)
        rec = eng.run(torch.full((1, 10), 50.0, dtype=F64))
        ys.append(rec.y[0]), xs.append(rec.x[0])
    y_eng, x_eng = torch.cat(ys).numpy(), torch.cat(xs).numpy()
    # the recursion
    x0 = y0 / K
    x_hist, y, y_ref, x_ref = [], y0, [], []
    x = x0
    for n in range(10 * len(commands)):
        y_ref.append(y)
        x = authors_fcn(fs, fs, commands[n // 10], x)
        x_hist.append(x)
        x_del = x_hist[n - m] if n - m >= 0 else x0
        y = a * y + K * (1 - a) * x_del
        x_ref.append(x)
    np.testing.assert_allclose(x_eng, x_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(y_eng, y_ref, rtol=1e-9, atol=1e-9)
    assert x_ref[1] == 0.0 and x_ref[2] == 16.0  # the jump to 0 inside the first hold
    assert min(x_ref) < 0 and max(x_ref) > 100


# ----------------------------------------------------------------------------- output-bias reset
def test_output_bias_reset_starts_from_a_zero_state_and_keeps_the_bias():
    B, N, L = 3, 80, 2.5
    env = ValveEnv(batch_size=[B], L=L, seed=5, episode_steps=N, reward_cfg=AUTHOR_REWARD, **AUTHOR_ENV)
    twin = ValveEnv(batch_size=[B], L=L, seed=5, episode_steps=N)  # the paper's reset, same seed
    td, td_twin = env.reset(), twin.reset()
    bias, ref = env.engine.y_now().clone(), env.reference.clone()
    # The same draws: the bias is the level the paper's reset starts the loop at rest at.
    torch.testing.assert_close(bias, twin.engine.y_now(), rtol=1e-12, atol=0)
    assert torch.equal(ref, twin.reference)
    assert torch.equal(env.engine.x, torch.zeros(B, dtype=F64))  # valve, delay line, process at 0
    assert torch.equal(env.engine.hist, torch.zeros_like(env.engine.hist))
    assert torch.equal(env.engine.z, torch.zeros_like(env.engine.z))
    obs = td["observation"].double()
    torch.testing.assert_close(obs[:, 0], bias, rtol=1e-6, atol=0)
    torch.testing.assert_close(obs[:, 1], ref - bias, rtol=1e-5, atol=1e-5)
    assert bool((obs[:, 2] == 0).all()) and bool((td_twin["valve_position"] > 0).all())

    # Hold a command in % (the identity map): 100 % slips to 100 - fD, -20 % to -20 + fD (negative),
    # 5 % < fS does not move the valve from 0.
    cmd = torch.tensor([100.0, -20.0, 5.0])
    x1 = np.array([100.0 - FD, -20.0 + FD, 0.0])
    t = np.arange(1, N + 1, dtype=float)
    y_analytic = bias.numpy()[:, None] + K * x1[:, None] * np.where(t > L, 1 - np.exp(-(t - L) / T), 0.0)
    # python-control: the unit step response of k / (T s + 1) on a 0.5 s grid, read at t - L
    grid = np.arange(0.0, N + 0.5, 0.5)
    resp = ct.step_response(ct.tf([K], [T, 1.0]), T=grid)
    step = np.array([resp.outputs[int(round((tk - L) / 0.5))] if tk > L else 0.0 for tk in t])
    np.testing.assert_allclose(y_analytic, bias.numpy()[:, None] + x1[:, None] * step, rtol=1e-9, atol=1e-9)

    ys, terminated, rewards = [], [], []
    for _ in range(N):
        out = env.step(td.set("action", cmd[:, None]))["next"]
        ys.append(env.engine.y_now().clone())
        terminated.append(out["terminated"][:, 0]), rewards.append(out["reward"][:, 0])
        td = out.exclude("reward", "done", "terminated", "truncated")
    y_env = torch.stack(ys, 1).numpy()
    np.testing.assert_allclose(y_env, y_analytic, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(env.engine.x.numpy(), x1, rtol=0, atol=1e-12)

    # The stop: y > 120 or y < 0 at the step where the formula first leaves [0, 120], with the
    # author's reward 1/max(|e|, 0.1) - 100 there, and 1/max(|e|, 0.1) before.
    term, rew = torch.stack(terminated, 1).numpy(), torch.stack(rewards, 1).double().numpy()
    for i in range(B):
        out = (y_analytic[i] > 120.0) | (y_analytic[i] < 0.0)
        np.testing.assert_array_equal(term[i], out)
        in_range = 1.0 / np.maximum(np.abs(ref[i].item() - y_analytic[i]), 0.1)
        np.testing.assert_allclose(rew[i], np.where(out, in_range - 100.0, in_range), rtol=1e-5, atol=1e-5)
    assert bool(term[0].any()) and not bool(term[2].any())  # 100 % leaves the range above; 5 % never moves


def test_output_bias_partial_reset_keeps_the_other_envs_and_their_bias():
    B = 4
    env = ValveEnv(batch_size=[B], seed=9, **AUTHOR_ENV)
    td = env.reset()
    for _ in range(5):
        td = env.step(td.set("action", torch.full((B, 1), 40.0)))["next"].exclude(
            "reward", "done", "terminated", "truncated")
    bias_before = env.engine.y_bias.clone()
    state = {name: getattr(env.engine, name).clone() for name in ("z", "x", "hist", "c")}
    mask = torch.tensor([True, False, False, True])
    td = env.reset(td.clone().set("_reset", mask[:, None]))
    keep = ~mask
    for name, before in state.items():
        assert torch.equal(getattr(env.engine, name)[keep], before[keep]), name
    assert torch.equal(env.engine.y_bias[keep], bias_before[keep])
    assert bool((env.engine.x[mask] == 0).all()) and bool((env.engine.z[mask] == 0).all())
    torch.testing.assert_close(env.engine.y_now()[mask], env.engine.y_bias[mask], rtol=0, atol=0)
    assert bool((td["observation"][mask][:, 2] == 0).all())  # the Euler sum restarts too


# ----------------------------------------------------------------------------- specs and the head
@pytest.mark.parametrize(("command_map", "clip", "spec"), [
    ("affine", True, Bounded(-1.0, 1.0, shape=(1,))), ("affine", False, Bounded(-1.0, 1.0, shape=(1,))),
    ("identity", True, Bounded(0.0, 100.0, shape=(1,))), ("identity", False, Unbounded(shape=(1,))),
])
def test_the_action_spec_follows_the_command_map_and_the_valve(command_map, clip, spec):
    env = ValveEnv(batch_size=[2], command_map=command_map, valve_clip=clip, seed=0)
    got = env.action_spec_unbatched
    assert type(got) is type(spec) and got.shape == spec.shape
    if isinstance(spec, Bounded):
        assert torch.equal(got.space.low, spec.space.low) and torch.equal(got.space.high, spec.space.high)
    assert isinstance(env.observation_spec["valve_position"], Bounded if clip else Unbounded)


SWITCHES = [dict(reset="output_bias"), dict(command_map="identity"), dict(valve_clip=False),
            dict(valve_boundary="zero"), dict(error_integral="euler"), dict(command_map="identity", valve_clip=False),
            AUTHOR_ENV]


@pytest.mark.parametrize("B", [1, 4])
@pytest.mark.parametrize("switch", SWITCHES, ids=lambda s: "+".join(f"{k}={v}" for k, v in s.items()))
def test_specs_with_each_switch_alone_and_all_of_them(switch, B):
    env = ValveEnv(batch_size=[B], episode_steps=2, reward_cfg=AUTHOR_REWARD, seed=1, **switch)
    check_env_specs(env, break_when_any_done="both")


def test_specs_of_the_transformed_author_env_without_normalisation():
    env = make_env(EnvConfig(num_envs=3, episode_steps=2, obs_norm=False, reset="output_bias",
                             command_map="identity", error_integral="euler"), AUTHOR_REWARD,
                   plant_kind="foptd", k=K, T=T, L=2.5, f_s=FS, f_d=FD, sim_dt=0.1, agent_dt=1.0, seed=1,
                   valve_clip=False, valve_boundary="zero")
    assert not any(type(t).__name__ == "ObservationNorm" for t in env.transform)
    check_env_specs(env, break_when_any_done="both")
    td = env.reset()
    base = env.base_env
    # raw observations: the flow, the error and the integral as the base env computed them
    torch.testing.assert_close(td["observation"][:, 0].double(), base.engine.y_now(), rtol=1e-6, atol=0)


def test_linear_head_is_the_unbounded_mlp_output():
    spec = Unbounded(shape=(1,))
    actor = make_actor(spec, [3], "tanh", head="linear")
    mlp = actor[0].module
    with torch.no_grad():
        mlp[-1].weight.fill_(200.0)  # large output weights: outputs far outside [-1, 1] and [0, 100]
    obs = torch.tensor([[60.0, 10.0, 300.0], [30.0, -5.0, -50.0], [0.0, 0.0, 0.0]])
    W1, b1, W2, b2 = (p.detach() for p in mlp.parameters())
    expected = torch.tanh(obs @ W1.T + b1) @ W2.T + b2  # FC(3) -> tanh -> FC(1), nothing after
    got = actor(TensorDict({"observation": obs}, [3]))["action"]
    torch.testing.assert_close(got, expected, rtol=1e-6, atol=1e-5)
    assert float(expected.abs().max()) > 100.0
    # the paper's tanh head cannot bound an unbounded spec: refused, naming the keys
    with pytest.raises(ConfigError, match=r"agent\.actor\.head=tanh.*Unbounded.*agent\.actor\.head=linear"):
        make_actor(spec, [3], "tanh", head="tanh")


def test_exploration_collector_and_env_take_the_unbounded_action_unclipped():
    B = 2
    env = ValveEnv(batch_size=[B], episode_steps=50, seed=3, **AUTHOR_ENV)  # no auto-reset in the batch
    spec = env.action_spec_unbatched
    actor = make_actor(spec, [3], "tanh", head="linear")
    mlp = actor[0].module
    with torch.no_grad():
        for p in mlp.parameters():
            p.zero_()
        mlp[-1].bias.fill_(150.0)  # the actor commands 150 % whatever it sees
    policy, noise = make_exploration(actor, spec, "ou", sigma_pct=0.3, decay=0.0)
    assert noise.ou.sigma == pytest.approx(0.3)  # 0.3 % of travel = 0.3 action units (the action is in %)
    collector = Collector(TransformedEnv(env, InitTracker()), policy, frames_per_batch=B * 5, total_frames=B * 5)
    batch = next(iter(collector))
    collector.shutdown()
    a = batch["action"]
    assert bool((a > 100.0).all()) and float((a - 150.0).abs().max()) < 5.0  # not projected onto [0, 100]
    # ... and the valve took the command unclipped (it slipped up from 0 to about 150 - fD)
    assert float(env.engine.x.min()) > 140.0


@pytest.mark.parametrize(("spec", "sigma"), [(Bounded(-1.0, 1.0, shape=(1,)), 0.006),
                                             (Bounded(0.0, 100.0, shape=(1,)), 0.3), (Unbounded(shape=(1,)), 0.3)])
def test_toolbox_sigma_is_a_share_of_the_travel_in_every_action_unit(spec, sigma):
    actor = make_actor(spec, [3], "tanh", head="linear")
    _, noise = make_exploration(actor, spec, "ou", sigma_pct=0.3, decay=0.0)
    assert noise.ou.sigma == pytest.approx(sigma, rel=1e-12)
    noise.step(10_000)
    assert float(noise.noise_scale) == 1.0  # no decay


def test_infinite_unclipped_command_is_refused_and_changes_nothing():
    env = ValveEnv(batch_size=[2], seed=0, **AUTHOR_ENV)
    td = env.reset()
    x, z = env.engine.x.clone(), env.engine.z.clone()
    with pytest.raises(FloatingPointError, match=r"infinite command in envs \[1\]"):
        env.step(td.set("action", torch.tensor([[10.0], [math.inf]])))
    assert torch.equal(env.engine.x, x) and torch.equal(env.engine.z, z)


# ----------------------------------------------------------------------------- policy.pt
class _OldExportedPolicy(nn.Module):
    """``policy.pt`` as written before the readings (agents/export.py at d90f2a2): no declarations."""

    def __init__(self, mlp, loc, scale, low, high, agent_dt: float):
        super().__init__()
        self.mlp = mlp
        self.register_buffer("loc", torch.as_tensor(loc, dtype=torch.float32))
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32))
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32).reshape(-1))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32).reshape(-1))
        self.agent_dt = float(agent_dt)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        a = torch.tanh(self.mlp((obs - self.loc) / self.scale))
        a = self.low + (self.high - self.low) * (a + 1.0) / 2.0
        return 50.0 * (a + 1.0)


def _scripted(module, tmp_path, name):
    path = tmp_path / name
    torch.jit.save(torch.jit.script(module), str(path))
    return torch.jit.load(str(path))


def test_policy_files_declare_their_reading_and_old_files_keep_working(tmp_path):
    torch.manual_seed(0)
    obs = torch.tensor([[50.0, 20.0, 400.0], [90.0, -30.0, -900.0]])
    loc, scale = [60.0, 0.0, 0.0], [25.0, 25.0, 1000.0]
    bounded = Bounded(-1.0, 1.0, shape=(1,))
    actor = make_actor(bounded, [3], "tanh")
    mlp = actor[0].module
    with torch.no_grad():
        raw = mlp((obs - torch.tensor(loc)) / torch.tensor(scale))
    plain = exported_module(actor, loc, scale, bounded, 1.0).mlp  # the scriptable copy of the MLP

    old = _scripted(_OldExportedPolicy(plain, loc, scale, -1.0, 1.0, 1.0), tmp_path, "old.pt")
    new = _scripted(exported_module(actor, loc, scale, bounded, 1.0), tmp_path, "new.pt")
    assert declared(old) == {"head": "tanh", "command_map": "affine", "obs_norm": True,
                             "error_integral": "continuous"}
    assert declared(new) == declared(old)
    assert type(policy_controller(old)) is PolicyController
    # the paper's reading: u = 50 (tanh(.) + 1), bit for bit the old file's
    assert torch.equal(new(obs), old(obs))
    torch.testing.assert_close(new(obs), 50.0 * (torch.tanh(raw) + 1.0), rtol=1e-6, atol=1e-5)

    # the author's: raw observations, no tanh, the action is the command in %, Euler integral
    author = make_actor(Unbounded(shape=(1,)), [3], "tanh", head="linear")
    author[0].module.load_state_dict(mlp.state_dict())
    with torch.no_grad():
        author[0].module[-1].bias.fill_(120.0)
        raw_author = author[0].module(obs)
    mod = _scripted(exported_module(author, [0.0] * 3, [1.0] * 3, Unbounded(shape=(1,)), 1.0, head="linear",
                                    command_map="identity", obs_norm=False, error_integral="euler",
                                    bounds=(-math.inf, math.inf)), tmp_path, "author.pt")
    assert declared(mod) == {"head": "linear", "command_map": "identity", "obs_norm": False,
                             "error_integral": "euler"}
    assert type(policy_controller(mod, 1.0)) is EulerPolicyController
    torch.testing.assert_close(mod(obs), raw_author, rtol=0, atol=0)
    assert float(mod(obs).max()) > 100.0  # unclipped
    # a linear head under a bounded spec is clipped as the env clips it
    clipped = exported_module(author, loc, scale, bounded, 1.0, head="linear")
    with torch.no_grad():
        a = author[0].module((obs - torch.tensor(loc)) / torch.tensor(scale)).clamp(-1.0, 1.0)
    torch.testing.assert_close(clipped(obs), 50.0 * (a + 1.0), rtol=0, atol=0)
    assert isinstance(clipped, ExportedPolicy)


# ----------------------------------------------------------------------------- the Euler integral
class _QuantisedPI(nn.Module):
    """``u = 30 + 0.5 e + 0.005 int e`` in [0, 50] % on a 50/64 % grid (exact in float32)."""

    def forward(self, obs):
        u = 30.0 + 0.5 * obs[..., 1:2] + 0.005 * obs[..., 2:3]
        q = 50.0 / 64.0
        return (torch.round(u / q) * q).clamp(0.0, 50.0)


def test_euler_integral_is_the_sum_of_past_errors_and_the_evaluation_feeds_the_same():
    N, h = 100, 0.1
    module = _QuantisedPI()
    env = ValveEnv(batch_size=[1], seed=4, error_integral="euler", command_map="identity")
    obs, ys = [], []

    def policy(td):
        obs.append(td["observation"][0].double().clone())
        ys.append(float(env.engine.y_now()[0]))
        return td.set("action", module(td["observation"]))

    env.rollout(N, policy=policy)
    o = torch.stack(obs)
    # int_e[k] = Ts sum_{j<k} e[j] with Ts = 1 s, from the errors the env itself showed
    expected = torch.cat([torch.zeros(1, dtype=F64), torch.cumsum(o[:-1, 1], 0)])
    torch.testing.assert_close(o[:, 2], expected, rtol=1e-5, atol=1e-3)
    assert float(o[:, 2].abs().max()) > 50.0
    # The evaluation's controller for such a policy feeds it the same sum: the same closed loop.
    ctrl = EulerPolicyController(module, dt=1.0)
    res = simulate(Plant.build("foptd", K, T, 2.5, FS, FD, h, 1), ctrl, Waveform.constant(float(env.reference[0])),
                   Disturbances(), h=h, duration=float(N), seed=0, y0=ys[0])
    np.testing.assert_allclose(np.array(ys), res.trace["y"][0, ::10], rtol=1e-9, atol=0)
    assert np.ptp(res.trace["x"][0]) > 1.0


# ----------------------------------------------------------------------------- the stop and rewards
@pytest.mark.parametrize(("y", "paper", "author"), [
    (120.0, False, False), (120.5, False, True), (200.0, False, True), (200.5, True, True),
    (0.0, True, False), (-1e-9, True, True), (50.0, False, False),
])
def test_stop_thresholds_of_both_readings(y, paper, author):
    yt, et = torch.tensor([y], dtype=F64), torch.tensor([2.0], dtype=F64)
    assert bool(reward(RewardConfig(), yt, et)[1]) is paper  # y <= 0 or y > 200
    assert bool(reward(AUTHOR_REWARD, yt, et)[1]) is author  # y < 0 or y > 120


@pytest.mark.parametrize(("e", "y", "hybrid", "authors"), [
    (0.05, 50.0, 1 / 0.15, 10.0),  # max(|e|, 0.1) = 0.1
    (-2.0, 50.0, 1 / 2.1, 0.5),
    (4.0, 230.0, -100.0, 0.25 - 100.0),  # out of range: penalty, or reward plus penalty (Add2)
    (-0.01, -1.0, -100.0, 10.0 - 100.0),
])
def test_rewards_of_both_readings(e, y, hybrid, authors):
    yt, et = torch.tensor([y], dtype=F64), torch.tensor([e], dtype=F64)
    torch.testing.assert_close(reward(RewardConfig(), yt, et)[0], torch.tensor([hybrid], dtype=F64))
    torch.testing.assert_close(reward(AUTHOR_REWARD, yt, et)[0], torch.tensor([authors], dtype=F64))


# ----------------------------------------------------------------------------- the kept agent
# Window 3, keep at 7, stop at 9. Running means (partial windows first, as the toolbox's):
#   k:      1    2    3      4      5    6      7
#   R_k:    5    9    8      6      10   10     10
#   mean:   5    7    22/3   23/3   8    26/3   10
# so the first agent kept is after episode 2 (mean 7 >= 7), and the stage stops at episode 7.
RETURNS = [5.0, 9.0, 8.0, 6.0, 10.0, 10.0, 10.0]


def test_running_mean_and_the_first_episode_reaching_a_threshold():
    means = [running_mean(RETURNS, k, 3) for k in range(1, 8)]
    np.testing.assert_allclose(means, [5, 7, 22 / 3, 23 / 3, 8, 26 / 3, 10], rtol=1e-12)
    assert first_reaching(RETURNS, 7.0, 3) == 2
    assert first_reaching(RETURNS, 9.0, 3) == 7
    assert first_reaching(RETURNS, 7.0, 3, start=2) == 3  # the first after episode 2
    assert first_reaching(RETURNS, 11.0, 3) is None


def test_kept_agent_is_the_first_above_and_the_stage_stops_above_the_second():
    actor = nn.Linear(1, 1)
    keep = KeptAgent("first_above", keep_at=7.0, stop_at=9.0, window=3)
    seen, stops = [], []
    for n in range(1, 8):  # one episode per round (one env), the weights change every round
        with torch.no_grad():
            actor.weight.fill_(float(n))
        keep.observe(RETURNS[:n], 1, actor)
        seen.append(keep.episode)
        stops.append(keep.stop_reason(RETURNS[:n], 1))
    assert seen == [None, 2, 2, 2, 2, 2, 2]
    assert stops[:6] == [None] * 6 and "keep_stop_at = 9 at episode 7" in stops[6]
    assert keep.actor(actor).weight.item() == 2.0 and actor.weight.item() == 7.0  # a copy, the live one untouched
    # Rounds of several episodes: the agent after the round that holds episode 2 (here episodes 1-3).
    keep3 = KeptAgent("first_above", 7.0, 9.0, 3)
    keep3.observe(RETURNS[:3], 3, actor)
    assert keep3.episode == 2 and keep3.actor(actor).weight.item() == 7.0
    # round trip through the checkpoint entry
    again = KeptAgent("first_above", 7.0, 9.0, 3)
    again.load_state_dict(keep.state_dict())
    assert again.episode == 2 and again.actor(actor).weight.item() == 2.0
    # the paper's rule keeps the last agent and never stops
    last = KeptAgent("last", 7.0, 9.0, 3)
    last.observe(RETURNS, 7, actor)
    assert last.actor(actor) is actor and last.stop_reason(RETURNS, 7) is None and last.summary() == {}
    # no running mean reaches the threshold: the last agent is kept
    never = KeptAgent("first_above", 100.0, None, 3)
    never.observe(RETURNS, 7, actor)
    assert never.actor(actor) is actor and never.summary() == {"keep": "first_above", "kept_episode": None}
