"""Issue 14's readings with issue 15's ``obs=`` and ``action=``: one observation builder and one action
path under every switch.

References: the forward-Euler sum ``Ts sum_{j<k} e[j]`` of the errors the env itself showed (the
author's Discrete-Time Integrator), the affine and identity command maps written out here, and the
evaluation's loop (``simulate`` with the controller ``policy_controller`` picks) as the second,
independent path through the same closed loop.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn
from torchrl.data import Bounded, Unbounded
from torchrl.envs.utils import check_env_specs

from valve_torchrl.agents.ddpg import make_actor
from valve_torchrl.agents.export import ExportedPolicy, export_policy, exported_module
from valve_torchrl.config import (
    ActionConfig,
    ConfigError,
    EnvConfig,
    ObsConfig,
    PlantConfig,
    RewardConfig,
)
from valve_torchrl.controllers.policy import (
    EulerPolicyController,
    declared,
    load_policy,
    policy_controller,
)
from valve_torchrl.controllers.policy_io import PolicyIO, policy_io
from valve_torchrl.envs import ValveEnv
from valve_torchrl.envs.transforms import make_env, observation_affine
from valve_torchrl.plant.loop import Plant
from valve_torchrl.plant.signals import Disturbances, Waveform
from valve_torchrl.simulation import simulate

K, T = 3.8163, 156.46
FS, FD = 8.4, 3.524
F64 = torch.float64


def io_of(obs_kind, k=None, action_kind="absolute", delta_max=None, tau_c=None) -> PolicyIO:
    return policy_io(ObsConfig(name=obs_kind, kind=obs_kind, k=k),
                     ActionConfig(name=action_kind, kind=action_kind, delta_max=delta_max, tau_c=tau_c),
                     PlantConfig())


class _Declared(nn.Module):
    """A stand-in for ``policy.pt``: ``f(obs)`` in %, declaring ``io`` and the reading's ``error_integral``."""

    def __init__(self, io: PolicyIO, f, error_integral: str):
        super().__init__()
        self.f, self.agent_dt, self.error_integral = f, 1.0, error_integral
        for name, value in io.attributes().items():
            setattr(self, name, value)

    def forward(self, obs):
        return self.f(obs)


def _step_on_grid(obs):
    """``p = 0.3 e + 0.002 int e - 0.01 sum(extra)`` in [-8, 8] % on a 1/64 % grid: ``a = p / 8`` is
    exact in float32, so the env's map of the action and the file's output command the same %."""
    p = (0.3 * obs[..., 1:2] + 0.002 * obs[..., 2:3] - 0.01 * obs[..., 3:].sum(-1, keepdim=True)).clamp(-8.0, 8.0)
    return torch.round(p * 64.0) / 64.0


# ----------------------------------------------------------------------------- the refusal
@pytest.mark.parametrize("action", [("incremental", 5.0, None), ("residual_pi", 5.0, 20.0)])
def test_incremental_and_residual_actions_refuse_the_identity_map_naming_both_keys(action):
    io = io_of("paper", None, *action)
    with pytest.raises(ConfigError, match=rf"action={action[0]}.*env\.command_map=affine.*env\.command_map=identity"):
        ValveEnv(batch_size=[1], io=io, command_map="identity")
    torch.manual_seed(0)
    actor = make_actor(Bounded(-1.0, 1.0, shape=(1,)), [3], "tanh", head="linear")
    with pytest.raises(ConfigError, match=r"env\.command_map"):
        exported_module(actor, [0.0] * 3, [1.0] * 3, Bounded(-1.0, 1.0, shape=(1,)), 1.0, io, command_map="identity")
    ValveEnv(batch_size=[1], io=io, command_map="affine")  # the affine map carries them
    ValveEnv(batch_size=[1], io=io_of("history", 2), command_map="identity", valve_clip=False)  # absolute takes either


# ----------------------------------------------------------------------------- the action path
def test_absolute_action_is_the_command_map_and_the_other_kinds_keep_minus_one_to_one():
    a = torch.tensor([[-1.5], [-0.25], [0.5], [1.2]])
    # absolute under identity, clipped valve: u = clip(a, 0, 100) (the action is the command in %)
    env = ValveEnv(batch_size=[4], seed=1, io=io_of("prev_command"), command_map="identity")
    assert isinstance(env.action_spec, Bounded) and float(env.action_spec.space.high.max()) == 100.0
    td = env.reset()
    td = env.step(td.set("action", torch.tensor([[-3.0], [40.0], [75.5], [130.0]])))
    assert env.command.command.tolist() == [0.0, 40.0, 75.5, 100.0]
    # the previous-command entry of the next observation is that command
    assert td["next", "observation"][:, 3].tolist() == [0.0, 40.0, 75.5, 100.0]
    # absolute under identity, unclipped valve (the author's): the action reaches the valve as it is
    env = ValveEnv(batch_size=[4], seed=1, command_map="identity", valve_clip=False)
    assert isinstance(env.action_spec, Unbounded)
    env.step(env.reset().set("action", torch.tensor([[-3.0], [40.0], [75.5], [130.0]])))
    assert env.command.command.tolist() == [-3.0, 40.0, 75.5, 130.0]
    # incremental under affine: u = clip(u_rest + 8 clip(a, -1, 1), 0, 100), whatever reaches it
    env = ValveEnv(batch_size=[4], seed=1, io=io_of("paper", None, "incremental", 8.0), valve_clip=False)
    td = env.reset()
    u_rest = env.engine.u.clone()
    env.step(td.set("action", a))
    expected = (u_rest + 8.0 * torch.tensor([-1.0, -0.25, 0.5, 1.0], dtype=F64)).clamp(0.0, 100.0)
    torch.testing.assert_close(env.command.command, expected, rtol=0, atol=0)


@pytest.mark.parametrize("switches", [
    dict(command_map="identity"),
    dict(command_map="identity", valve_clip=False, valve_boundary="zero", reset="output_bias",
         error_integral="euler"),
])
@pytest.mark.parametrize("obs", [("valve_position", None), ("history", 2)])
def test_the_specs_hold_under_every_reading_and_kind(switches, obs):
    env = ValveEnv(batch_size=[3], seed=2, io=io_of(*obs), **switches)
    check_env_specs(env)
    assert env.observation_spec["observation"].shape == (3, env.observer.width)


# ----------------------------------------------------------------------------- the observation
def test_obs_norm_switches_the_whole_normalisation_of_a_wider_kind():
    io = io_of("history", 2)
    on, off = EnvConfig(num_envs=2), EnvConfig(num_envs=2, obs_norm=False)
    loc, scale = observation_affine(on, io)
    assert loc == [60.0, 0.0, 0.0, 60.0, 50.0, 60.0, 50.0]
    assert scale == [25.0, 25.0, 1000.0, 25.0, 50.0, 25.0, 50.0]
    assert observation_affine(off, io) == ([0.0] * 7, [1.0] * 7)
    kw = dict(plant_kind="foptd", k=K, T=T, L=2.5, f_s=FS, f_d=FD, sim_dt=0.1, agent_dt=1.0, seed=3, io=io)
    raw = make_env(off, RewardConfig(), **kw).reset()["observation"]
    base = ValveEnv(batch_size=[2], L=2.5, f_s=FS, f_d=FD, seed=3, io=io).reset()["observation"]
    assert torch.equal(raw, base)  # no ObservationNorm at all
    normed = make_env(on, RewardConfig(), **kw).reset()["observation"]
    torch.testing.assert_close(normed, (base - torch.tensor(loc)) / torch.tensor(scale))


@pytest.mark.parametrize(("obs", "action"), [
    (("prev_command", None), ("absolute", None, None)),
    (("history", 2), ("incremental", 8.0, None)),
    (("valve_position", None), ("residual_pi", 8.0, 20.0)),
])
def test_the_euler_integral_feeds_every_kind_in_the_env_and_the_evaluation_alike(obs, action):
    """``env.error_integral=euler``: the ``int e`` entry is ``Ts sum_{j<k} e[j]`` of the errors the
    env showed, for any kind; the residual PI takes the same sum; and the evaluation's controller
    for a file declaring ``euler`` and the kind closes the same loop, flow for flow."""
    io = io_of(*obs, *action)
    if io.action_kind == "absolute":
        def f(o):
            u = 30.0 + 0.5 * o[..., 1:2] + 0.005 * o[..., 2:3] + 0.01 * o[..., 3:].sum(-1, keepdim=True)
            return torch.round(u.clamp(0.0, 50.0) * 64.0 / 50.0) * 50.0 / 64.0  # a = u/50 - 1, exact
    else:
        f = _step_on_grid
    N, h, Lx = 120, 0.1, 2.5
    env = ValveEnv(batch_size=[1], L=Lx, f_s=FS, f_d=FD, seed=7, io=io, error_integral="euler")
    obs_seen, ys = [], []

    def policy(td):
        obs_seen.append(td["observation"][0].double().clone())
        ys.append(float(env.engine.y_now()[0]))
        p = f(td["observation"])
        return td.set("action", p / 50.0 - 1.0 if io.action_kind == "absolute" else p / 8.0)

    env.rollout(N, policy=policy)
    o = torch.stack(obs_seen)
    expected = torch.cat([torch.zeros(1, dtype=F64), torch.cumsum(o[:-1, 1], 0)])  # Ts = 1 s
    torch.testing.assert_close(o[:, 2], expected, rtol=1e-5, atol=1e-3)
    assert float(o[:, 2].abs().max()) > 20.0
    module = _Declared(io, f, "euler")
    ctrl = policy_controller(module, 1.0)
    assert type(ctrl) is EulerPolicyController and ctrl.io == io
    res = simulate(Plant.build("foptd", K, T, Lx, FS, FD, h, 1), ctrl, Waveform.constant(float(env.reference[0])),
                   Disturbances(), h=h, duration=float(N), seed=0, y0=ys[0])
    np.testing.assert_allclose(np.array(ys), res.trace["y"][0, ::10], rtol=1e-9, atol=0)
    assert np.ptp(res.trace["x"][0]) > 1.0  # the valve moved


# ----------------------------------------------------------------------------- policy.pt
def test_policy_files_declare_both_sets_and_a_linear_incremental_head_is_clipped(tmp_path):
    torch.manual_seed(0)
    io = io_of("history", 2, "incremental", 6.0)
    spec = Bounded(-1.0, 1.0, shape=(1,))
    actor = make_actor(spec, [3], "tanh", obs_dim=io.width, head="linear")
    with torch.no_grad():
        actor[0].module[-1].bias.fill_(3.0)  # drive the linear output beyond [-1, 1]
    loc, scale = [0.0] * 7, [1.0] * 7
    path = export_policy(actor, loc, scale, spec, 1.0, tmp_path / "policy.pt", io, head="linear", obs_norm=False,
                         error_integral="euler")
    policy = load_policy(path)
    assert declared(policy) == {"head": "linear", "command_map": "affine", "obs_norm": False, "error_integral": "euler"}
    assert (policy.obs_kind, policy.obs_k, list(policy.obs_keys)) == ("history", 2, list(io.keys))
    assert (policy.action_kind, policy.action_delta_max) == ("incremental", 6.0)
    obs = torch.randn(50, 7) * 20.0
    with torch.no_grad():
        a = actor[0].module(obs).clamp(-1.0, 1.0)
    torch.testing.assert_close(policy(obs), 6.0 * a, rtol=0, atol=0)
    assert float(policy(obs).max()) == 6.0  # the clip bites
    assert type(policy_controller(policy)) is EulerPolicyController
    # absolute under identity: the file's output is the action itself
    absolute = exported_module(actor, loc, scale, Unbounded(shape=(1,)), 1.0, io_of("history", 2), head="linear",
                               command_map="identity", bounds=(-math.inf, math.inf))
    assert isinstance(absolute, ExportedPolicy)
    with torch.no_grad():
        torch.testing.assert_close(absolute(obs), actor[0].module(obs), rtol=0, atol=0)
