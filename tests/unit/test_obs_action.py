"""``obs=`` and ``action=`` (issue 15): observation vectors and action maps against hand-computed
tables, the env against the evaluation's ``PolicyController``, the residual PI against the PID's
own law with SIMC gains, ``policy.pt``'s declared input, old policy files, and bad input.

References: tables worked out by hand from the formulas of ``controllers/observation.py`` and
``controllers/actions.py``; the PID (``controllers.pid.PID``) with the SIMC gains computed here from
Skogestad's formulas; and a ``policy.pt`` written by the export code of commit d90f2a2, before
either key existed (``tests/fixtures/policy_v1``).
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn
from torchrl.data import Bounded
from torchrl.envs.utils import check_env_specs

from valve_torchrl.agents.ddpg import make_actor
from valve_torchrl.agents.export import export_policy, exported_module
from valve_torchrl.config import (
    ActionConfig,
    ConfigError,
    EnvConfig,
    ObsConfig,
    PlantConfig,
    RewardConfig,
)
from valve_torchrl.controllers.actions import make_action_map
from valve_torchrl.controllers.observation import make_observer
from valve_torchrl.controllers.pid import PID
from valve_torchrl.controllers.policy import PolicyController, PolicyError, load_policy
from valve_torchrl.controllers.policy_io import PolicyIO, policy_io
from valve_torchrl.envs import ValveEnv
from valve_torchrl.envs.transforms import make_env
from valve_torchrl.plant.loop import Plant
from valve_torchrl.plant.signals import Disturbances, HeldGaussian, Waveform
from valve_torchrl.simulation import simulate

K, T, L = 3.8163, 156.46, 2.5
FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "policy_v1"
F64 = dict(dtype=torch.float64)

OBS_KINDS = [("paper", None), ("prev_command", None), ("valve_position", None), ("history", 3)]
ACTION_KINDS = [("absolute", None, None), ("incremental", 8.0, None), ("residual_pi", 8.0, 20.0)]


def io_of(obs_kind, k, action_kind, delta_max, tau_c) -> PolicyIO:
    return policy_io(ObsConfig(name=obs_kind, kind=obs_kind, k=k),
                     ActionConfig(name=action_kind, kind=action_kind, delta_max=delta_max, tau_c=tau_c),
                     PlantConfig())


def t64(*values):
    return torch.tensor(values, **F64)


# ----------------------------------------------------------------------------- observations by hand
def test_paper_observation_is_y_e_int_e():
    obs = make_observer("paper")
    assert obs.keys == ("y", "e", "int_e") and obs.width == 3
    v = obs.observe(t64(50.0, 20.0), t64(1.5, -2.0), t64(30.0, 0.0), t64(9.0, 9.0))
    torch.testing.assert_close(v, t64([50.0, 1.5, 30.0], [20.0, -2.0, 0.0]), rtol=0, atol=0)


def test_prev_command_observation_by_hand():
    obs = make_observer("prev_command")
    assert obs.keys == ("y", "e", "int_e", "u_prev")
    obs.reset(t64(40.0, 60.0), t64(10.5, 15.7))  # at rest: u_{-1} is the rest command
    torch.testing.assert_close(obs.observe(t64(40.0, 60.0), t64(0.0, 1.0), t64(0.0, 0.0)),
                               t64([40.0, 0.0, 0.0, 10.5], [60.0, 1.0, 0.0, 15.7]), rtol=0, atol=0)
    obs.record(t64(40.0, 60.0), t64(70.0, 0.0))  # the commands chosen at t = 0
    torch.testing.assert_close(obs.observe(t64(41.0, 59.0), t64(-1.0, 2.0), t64(0.1, 0.2)),
                               t64([41.0, -1.0, 0.1, 70.0], [59.0, 2.0, 0.2, 0.0]), rtol=0, atol=0)


def test_valve_position_observation_by_hand():
    obs = make_observer("valve_position")
    assert obs.keys == ("y", "e", "int_e", "x") and obs.measures_valve and not obs.has_memory
    torch.testing.assert_close(obs.observe(t64(40.0), t64(2.0), t64(3.0), t64(12.25)),
                               t64([40.0, 2.0, 3.0, 12.25]), rtol=0, atol=0)


def test_history_observation_by_hand():
    """k = 2: (y, e, int e, y_1, u_1, y_2, u_2), newest first, filled at rest."""
    obs = make_observer("history", 2)
    assert obs.keys == ("y", "e", "int_e", "y_1", "u_1", "y_2", "u_2") and obs.width == 7
    obs.reset(t64(30.0), t64(7.0))
    rows = []
    for y, e, ie, u in [(30.0, 5.0, 0.0, 50.0), (31.0, 4.0, 4.5, 20.0), (33.0, 2.0, 7.5, 10.0)]:
        rows.append(obs.observe(t64(y), t64(e), t64(ie))[0].tolist())
        obs.record(t64(y), t64(u))
    assert rows == [[30.0, 5.0, 0.0, 30.0, 7.0, 30.0, 7.0],
                    [31.0, 4.0, 4.5, 30.0, 50.0, 30.0, 7.0],
                    [33.0, 2.0, 7.5, 31.0, 20.0, 30.0, 50.0]]
    # A masked reset refills only the masked envs
    obs = make_observer("history", 1)
    obs.reset(t64(10.0, 20.0), t64(1.0, 2.0))
    obs.record(t64(10.0, 20.0), t64(5.0, 6.0))
    obs.reset(t64(90.0, 80.0), t64(9.0, 8.0), mask=torch.tensor([False, True]))
    assert obs.observe(t64(0.0, 0.0), t64(0.0, 0.0), t64(0.0, 0.0))[:, 3:].tolist() == [[10.0, 5.0], [80.0, 8.0]]


def test_normalisation_extends_from_the_physics():
    base = ([60.0, 0.0, 0.0], [25.0, 25.0, 1000.0])
    assert make_observer("paper").norm(*base) == base
    assert make_observer("prev_command").norm(*base) == ([60.0, 0.0, 0.0, 50.0], [25.0, 25.0, 1000.0, 50.0])
    assert make_observer("valve_position").norm(*base) == ([60.0, 0.0, 0.0, 50.0], [25.0, 25.0, 1000.0, 50.0])
    assert make_observer("history", 2).norm(*base) == ([60.0, 0.0, 0.0, 60.0, 50.0, 60.0, 50.0],
                                                       [25.0, 25.0, 1000.0, 25.0, 50.0, 25.0, 50.0])


# ----------------------------------------------------------------------------- action maps by hand
def test_absolute_map_is_the_papers_affine_map():
    m = make_action_map("absolute")
    a = t64(-1.0, -0.5, 0.0, 0.5, 1.0)
    assert m.command(m.pct(a), None, None).tolist() == [0.0, 25.0, 50.0, 75.0, 100.0]


def test_incremental_map_by_hand():
    m = make_action_map("incremental", delta_max=10.0)
    m.reset(t64(30.0))
    got = []
    for a in [1.0, 1.0, -0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, -1.0]:
        u = m.command(m.pct(t64(a)), None, None)
        m.commit(u)
        got.append(u.item())
    # 30 -> 40, 50, 45, 55, 65, 75, 85, 95, 100 (clipped to the travel), 90
    assert got == [40.0, 50.0, 45.0, 55.0, 65.0, 75.0, 85.0, 95.0, 100.0, 90.0]
    m.reset(t64(3.0))
    assert m.command(m.pct(t64(-1.0)), None, None).item() == 0.0  # clipped at the closed end


def test_residual_map_by_hand():
    m = make_action_map("residual_pi", delta_max=4.0, Kp=2.0, Ki=0.5)
    m.reset(t64(13.0, 13.0, 13.0))
    e, ie, a = t64(1.0, -3.0, 50.0), t64(4.0, 2.0, 0.0), t64(0.5, -1.0, 0.0)
    # 13 + 2 e + 0.5 int e + 4 a: 13 + 2 + 2 + 2 = 19; 13 - 6 + 1 - 4 = 4; 13 + 100 -> 100 (clipped)
    assert m.command(m.pct(a), e, ie).tolist() == [19.0, 4.0, 100.0]


def test_simc_gains_of_the_residual_follow_the_plant():
    """Kp = T / (k (tau_c + L)), Ti = min(T, 4 (tau_c + L)) (Skogestad 2003), worked out here."""
    io = io_of("paper", None, "residual_pi", 10.0, 20.0)
    Kp = 156.46 / (3.8163 * 22.5)
    assert math.isclose(io.Kp, Kp, rel_tol=1e-12) and math.isclose(io.Ki, Kp / 90.0, rel_tol=1e-12)
    assert round(io.Kp, 3) == 1.822 and round(io.Ki, 5) == 0.02025  # the baselines' SIMC PI at 20 s
    grade1 = policy_io(ObsConfig(), ActionConfig(name="r", kind="residual_pi", delta_max=10.0, tau_c=None),
                       PlantConfig(L=0.1))  # tau_c null: SIMC's tight tau_c = L
    assert math.isclose(grade1.Kp, 156.46 / (3.8163 * 0.2), rel_tol=1e-12)
    assert math.isclose(grade1.Ki, grade1.Kp / 0.8, rel_tol=1e-12)


def test_residual_pi_is_the_pids_law_with_the_simc_gains():
    """u_rest + Kp e + Ki int e is PID._law at Kd = 0 with the integral carrying u_rest."""
    io = io_of("paper", None, "residual_pi", 10.0, 20.0)
    m = io.action_map()
    u_rest = t64(13.1, 0.0, 40.0)
    m.reset(u_rest)
    pid = PID(io.Kp, io.Ki, 0.0, 0.0114, 1.0)
    e, ie = t64(2.0, 30.0, -5.0), t64(100.0, 0.0, -300.0)
    torch.testing.assert_close(m.pi(e, ie), pid._law(u_rest / io.Ki + ie, torch.zeros(3, **F64), e),
                               rtol=1e-12, atol=1e-12)


def test_residual_pi_with_zero_residual_runs_the_loop_as_the_sampled_pi():
    """The closed loop of a zero-residual policy is the SIMC PI at controller.dt = 1 s (saturated to
    the travel, no anti-windup), on Expt-2's waveform with its reference noise."""
    io = io_of("paper", None, "residual_pi", 10.0, 20.0)
    h, dur = 0.1, 2000.0
    ref = Waveform(times=tuple(200.0 * i for i in range(10)), values=(50, 80, 60, 90, 40, 70, 30, 85, 55, 75))
    noise = Disturbances(reference=HeldGaussian(sigma=0.01))
    plant = Plant.build("foptd", K, T, L, 8.4, 3.524, h, 1)
    zero = DeclaredPolicy(io, lambda obs: torch.zeros(*obs.shape[:-1], 1))
    rl = simulate(plant, PolicyController(zero, 1.0), ref, noise, h=h, duration=dur, seed=0)
    pi = simulate(plant, PID(io.Kp, io.Ki, 0.0, 0.0114, 1.0, saturate=True, anti_windup=False), ref, noise,
                  h=h, duration=dur, seed=0)
    np.testing.assert_allclose(rl.trace["u"], pi.trace["u"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(rl.trace["y"], pi.trace["y"], rtol=1e-9, atol=1e-9)
    assert rl.metrics["valve_travel"][0] > 100.0  # the PI did work


# ----------------------------------------------------------------------------- the env
@pytest.mark.parametrize(("obs", "action"), list(itertools.product(OBS_KINDS, ACTION_KINDS)))
def test_specs_every_obs_and_action_kind(obs, action):
    io = io_of(*obs, *action)
    env = ValveEnv(batch_size=[3], episode_steps=2, seed=0, io=io)
    check_env_specs(env, break_when_any_done="both")
    assert env.observation_spec["observation"].shape == (3, io.width)
    transformed = make_env(EnvConfig(num_envs=3, episode_steps=2), RewardConfig(), plant_kind="foptd", k=K, T=T,
                           L=L, f_s=8.4, f_d=3.524, sim_dt=0.1, agent_dt=1.0, seed=1, io=io)
    check_env_specs(transformed, break_when_any_done="both")
    norm = transformed.transform[0]
    assert norm.loc.tolist() == io.norm([60.0, 0.0, 0.0], [25.0, 25.0, 1000.0])[0]


def test_env_observations_and_commands_by_hand():
    """History (k = 2) with incremental actions: each observation and command from the float64
    state and the formulas, step by step."""
    io = io_of("history", 2, "incremental", 8.0, None)
    B = 2
    env = ValveEnv(batch_size=[B], seed=5, io=io)
    td = env.reset()
    y0 = env.engine.y_now().clone()
    u_rest = y0 / K  # at rest: x0 = y0 / k, the command at rest
    torch.testing.assert_close(env.engine.u, u_rest, rtol=1e-12, atol=0)
    past = [(y0, u_rest), (y0, u_rest)]
    u_prev = u_rest
    actions = torch.tensor([[1.0, -1.0], [0.5, 0.25], [-0.75, 1.0], [1.0, 1.0]])
    for a in actions:
        y, ie = env.engine.y_now(), env.engine.c[:, 0]
        want = torch.stack([y, env.reference - y, ie, past[0][0], past[0][1], past[1][0], past[1][1]], -1)
        torch.testing.assert_close(td["observation"], want.to(torch.float32), rtol=0, atol=0)
        td = env.step(td.set("action", a[:, None]))
        u = (u_prev + 8.0 * a.double()).clamp(0.0, 100.0)
        torch.testing.assert_close(env.command.command, u, rtol=0, atol=1e-12)
        past = [(y, u), past[0]]
        u_prev = u
        td = td["next"].exclude("reward", "done", "terminated", "truncated")


def test_env_valve_position_and_prev_command_are_the_loops():
    for kind, entry in (("valve_position", lambda env, u: env.engine.x), ("prev_command", lambda env, u: u)):
        env = ValveEnv(batch_size=[3], seed=2, io=io_of(kind, None, "absolute", None, None))
        td = env.reset()
        for a in torch.tensor([[0.2, -0.6, 0.9], [-0.4, 0.1, 0.3]]):
            td = env.step(td.set("action", a[:, None]))["next"]
            want = entry(env, 50.0 * (a.double() + 1.0)).to(torch.float32)
            torch.testing.assert_close(td["observation"][:, 3], want, rtol=0, atol=1e-5)


def test_a_nan_action_changes_no_memory():
    env = ValveEnv(batch_size=[2], seed=1, io=io_of("history", 2, "incremental", 8.0, None))
    td = env.reset()
    td = env.step(td.set("action", torch.tensor([[0.5], [0.5]])))["next"]
    past, u_prev = env.observer.past.clone(), env.action_map.u_prev.clone()
    with pytest.raises(FloatingPointError, match=r"action.*NaN"):
        env.step(td.clone().set("action", torch.tensor([[0.0], [float("nan")]])))
    assert torch.equal(env.observer.past, past) and torch.equal(env.action_map.u_prev, u_prev)


# ----------------------------------------------------------------------------- env = evaluation
class DeclaredPolicy(nn.Module):
    """A stand-in for ``policy.pt``: ``f(obs)`` in %, with ``io``'s attributes declared."""

    def __init__(self, io: PolicyIO, f, agent_dt: float = 1.0):
        super().__init__()
        self.f, self.agent_dt = f, agent_dt
        for name, value in io.attributes().items():
            setattr(self, name, value)

    def forward(self, obs):
        return self.f(obs)


def quantised_policy(io: PolicyIO):
    """A closed-loop stand-in: for absolute a command in [0, 50] % (the flow stays below 200) on a
    grid of 50/64 % (a = u/50 - 1 is exact in float32); else a step in [-8, 8] % = delta_max a on a
    grid of 1/64 % (a = p/8 exact). So the env's float64 map of the action and the file's output
    agree exactly, and both loops command the same %."""
    q = 50.0 / 64.0 if io.action_kind == "absolute" else 1.0 / 64.0

    def f(obs):
        e, ie = obs[..., 1:2], obs[..., 2:3]
        extra = obs[..., 3:].sum(-1, keepdim=True) * 0.01
        if io.action_kind == "absolute":
            p = (30.0 + 0.5 * e + 0.005 * ie + extra).clamp(0.0, 50.0)
        else:
            p = (0.3 * e + 0.002 * ie - extra).clamp(-8.0, 8.0)
        return torch.round(p / q) * q

    return f


def _recording(env, ys, f, io):
    """The rollout's policy: records the float64 flow, acts with ``f``'s output as an action."""

    def policy(td):
        ys.append(float(env.engine.y_now()[0]))
        p = f(td["observation"])
        return td.set("action", p / 50.0 - 1.0 if io.action_kind == "absolute" else p / 8.0)

    return policy


@pytest.mark.parametrize(("obs", "action"), list(itertools.product(OBS_KINDS, ACTION_KINDS)))
def test_env_closed_loop_matches_the_evaluation_for_every_kind(obs, action):
    """The env and ``PolicyController`` build the same observation and apply the same action map:
    with the same policy, the two closed loops give the same flow (grade I.1 and nominal plants)."""
    io = io_of(*obs, *action)
    f = quantised_policy(io)
    module = DeclaredPolicy(io, f)
    for Lx, fS, fD in [(2.5, 8.4, 3.524), (0.1, 0.84, 0.3524)]:
        N, h = 120, 0.1
        env = ValveEnv(batch_size=[1], L=Lx, f_s=fS, f_d=fD, seed=7, io=io)  # a step up: 27.9 -> 36.6
        ys = []
        env.rollout(N, policy=_recording(env, ys, f, io))
        y0, ref = ys[0], float(env.reference[0])
        res = simulate(Plant.build("foptd", K, T, Lx, fS, fD, h, 1), PolicyController(module, dt=1.0),
                       Waveform.constant(ref), Disturbances(), h=h, duration=float(N), seed=0, y0=y0)
        np.testing.assert_allclose(np.array(ys), res.trace["y"][0, ::10], rtol=1e-9, atol=0)
        assert np.ptp(res.trace["x"][0]) > 1.0  # the valve moved


def test_a_stateful_policy_at_the_simulator_step_is_called_once_per_step():
    """At controller.dt = sim.dt the engine speculates over chunks; a policy with memory is called
    exactly once per committed step, so its previous command is the trace's."""
    io = io_of("prev_command", None, "absolute", None, None)
    seen = []

    def f(obs):
        seen.append(obs.clone())
        return (20.0 + 2.0 * obs[..., 1:2]).clamp(0.0, 50.0)

    h, n = 0.1, 300
    res = simulate(Plant.build("foptd", K, T, L, 8.4, 3.524, h, 1), PolicyController(DeclaredPolicy(io, f, h), h),
                   Waveform.constant(60.0), Disturbances(), h=h, duration=n * h, seed=0, y0=40.0)
    obs = torch.cat(seen, 1)[0]  # (n, 4)
    assert obs.shape == (n, 4)
    u = torch.as_tensor(res.trace["u"][0])
    torch.testing.assert_close(obs[1:, 3], u[:-1].to(torch.float32), rtol=0, atol=1e-5)
    assert math.isclose(float(obs[0, 3]), 40.0 / K, rel_tol=1e-6)  # at rest: u = x0 = y0 / k


# ----------------------------------------------------------------------------- policy.pt
def _export(path, io: PolicyIO, seed=0):
    torch.manual_seed(seed)
    spec = Bounded(-1.0, 1.0, shape=(1,))
    actor = make_actor(spec, [3], "tanh", obs_dim=io.width)
    loc, scale = io.norm([60.0, 0.0, 0.0], [25.0, 25.0, 1000.0])
    return export_policy(actor, loc, scale, spec, 1.0, path, io), actor, loc, scale


def test_policy_file_declares_its_input_and_action(tmp_path):
    io = io_of("history", 2, "residual_pi", 8.0, 20.0)
    path, actor, loc, scale = _export(tmp_path / "policy.pt", io)
    m = load_policy(path)
    assert (m.obs_kind, list(m.obs_keys), m.obs_k) == ("history", ["y", "e", "int_e", "y_1", "u_1", "y_2", "u_2"], 2)
    assert (m.action_kind, m.action_delta_max) == ("residual_pi", 8.0)
    assert (m.action_Kp, m.action_Ki) == (io.Kp, io.Ki) and m.agent_dt == 1.0
    ctrl = PolicyController(m)
    assert ctrl.io == io and ctrl.stateful_output and not ctrl.measures_valve
    # Its output is the residual in %: delta_max tanh(mlp((obs - loc) / scale)), computed here
    obs = torch.randn(5, 7) * torch.tensor(scale) + torch.tensor(loc)
    mlp = actor[0].module
    with torch.no_grad():
        torch.testing.assert_close(m(obs), 8.0 * torch.tanh(mlp((obs - torch.tensor(loc)) / torch.tensor(scale))),
                                   rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize(("obs", "action"), [("history", "absolute"), ("prev_command", "absolute"),
                                             ("paper", "incremental")])
def test_another_sample_time_is_refused_for_a_policy_with_memory(obs, action, tmp_path):
    """A history's spacing and an increment are per agent step: controller.dt must be the file's."""
    io = io_of(obs, 2 if obs == "history" else None, action, 8.0 if action == "incremental" else None, None)
    m = load_policy(_export(tmp_path / "policy.pt", io)[0])
    with pytest.raises(ValueError, match=r"^controller.dt = 2 s: the policy .* agent_dt = 1 s"):
        PolicyController(m, dt=2.0)
    assert PolicyController(m, dt=1.0).dt == 1.0 and PolicyController(m).dt == 1.0


def test_a_static_policy_runs_at_another_sample_time(tmp_path):
    """(y, e, int e) -> u has no memory: another controller.dt is a legitimate experiment."""
    m = load_policy(_export(tmp_path / "policy.pt", PolicyIO())[0])
    assert PolicyController(m, dt=2.0).dt == 2.0


def test_a_paper_policy_file_keeps_spec_s_contract(tmp_path):
    """obs=paper, action=absolute: (..., 3) (y, e, int e) -> (..., 1) valve %, u = 50 (a + 1)."""
    path, actor, loc, scale = _export(tmp_path / "policy.pt", PolicyIO())
    m = load_policy(path)
    assert m.obs_kind == "paper" and list(m.obs_keys) == ["y", "e", "int_e"] and m.action_kind == "absolute"
    obs = torch.tensor([[30.0, 40.0, 0.0], [70.0, -10.0, 250.0]])
    with torch.no_grad():
        a = torch.tanh(actor[0].module((obs - torch.tensor(loc)) / torch.tensor(scale)))
        assert torch.equal(m(obs), 50.0 * (a + 1.0))


def test_an_old_policy_file_keeps_working():
    """policy.pt exported by the code before obs= and action= (commit d90f2a2): no attributes, read
    as the paper's (..., 3) absolute policy; it computes what it computed then, in the loop too."""
    want = json.loads((FIXTURE / "expected.json").read_text())
    m = load_policy(FIXTURE / "policy.pt")
    assert not hasattr(m, "obs_kind") and m.agent_dt == 1.0
    obs = torch.tensor(want["observations"])
    with torch.no_grad():
        assert m(obs)[:, 0].tolist() == want["commands"]
    ctrl = PolicyController(m)
    assert ctrl.io == PolicyIO() and not ctrl.stateful_output
    y, e, ie = (obs[:, i].double()[:, None] for i in range(3))
    u = ctrl.output(ie[..., None], y + e, y)
    assert u[:, 0].to(torch.float32).tolist() == want["commands"]
    res = simulate(Plant.build("foptd", K, T, L, 8.4, 3.524, 0.1, 1), ctrl, Waveform.constant(60.0), Disturbances(),
                   h=0.1, duration=50.0, seed=0, y0=30.0)
    assert np.isfinite(res.metrics["iae"]).all()


def test_an_old_policy_file_evaluates_through_the_app(app_cfg, tmp_path):
    from valve_torchrl.evaluation import run_evaluation

    run_evaluation(app_cfg("evaluate", ["experiment=expt1_constant", "controller=ddpg", "sim.duration=60",
                                        "figures=false", f"policy={FIXTURE / 'policy.pt'}"]), tmp_path)
    assert np.isfinite(json.loads((tmp_path / "metrics.json").read_text())["ddpg"]["iae"])


def test_a_policy_file_with_an_unknown_or_inconsistent_declaration_is_refused(tmp_path):
    path, *_ = _export(tmp_path / "policy.pt", PolicyIO())
    m = load_policy(path)

    class Renamed(nn.Module):
        def __init__(self, **attrs):
            super().__init__()
            self.inner = m
            self.agent_dt = 1.0
            for k, v in {**PolicyIO().attributes(), **attrs}.items():
                setattr(self, k, v)

        def forward(self, obs):
            return self.inner(obs)

    for i, (attrs, message) in enumerate([({"obs_kind": "sensor_fusion"}, r"obs.kind must be one of \[.*\], got 'sensor_fusion'"),
                           ({"action_kind": "jerk"}, r"action.kind must be one of"),
                           ({"obs_keys": ["y", "e", "x"]}, r"obs_keys: the policy declares \['y', 'e', 'x'\]"),
                           # int() would read 2.5 as 2 pairs, a policy of 7 inputs that was not declared
                           ({"obs_kind": "history", "obs_k": 2.5}, r"obs_k: the policy declares 2.5, which is not a whole"),
                           ({"obs_kind": "history", "obs_k": float("inf")}, r"obs_k: the policy declares inf, which"),
                           # a residual without its PI's gains (a missing gain reads 0), or with broken ones,
                           # used to load and run the residual alone, or a bang-bang PI
                           *(({"action_kind": "residual_pi", "action_delta_max": 8.0, "action_Kp": kp, "action_Ki": ki},
                              rf"residual_pi needs the PI's gains finite and > 0 .*, got {name} = {bad}")
                             for kp, ki, name, bad in [(0.0, 0.0, "Kp", "0.0"), (float("inf"), 0.02, "Kp", "inf"),
                                                       (-2.04, -0.0254, "Kp", "-2.04"), (2.04, float("nan"), "Ki", "nan"),
                                                       (2.04, 0.0, "Ki", "0.0")])]):
        bad = tmp_path / f"bad_{i}.pt"
        torch.jit.save(torch.jit.script(Renamed(**attrs)), str(bad))
        with pytest.raises(PolicyError, match=rf"policy: {bad} declares an observation or action .*{message}"):
            load_policy(bad)


def test_a_policy_whose_width_is_not_its_declared_observation_is_refused(tmp_path):
    io = io_of("history", 2, "absolute", None, None)
    torch.manual_seed(0)
    spec = Bounded(-1.0, 1.0, shape=(1,))
    actor = make_actor(spec, [3], "tanh", obs_dim=3)  # a paper network declared as history
    path = export_policy(actor, [60.0, 0.0, 0.0], [25.0, 25.0, 1000.0], spec, 1.0, tmp_path / "policy.pt", io)
    with pytest.raises(PolicyError, match=r"takes inputs of shape \(\.\.\., 3\), but this loop feeds \(\.\.\., 7\) = "
                                          r"\(y, e, int_e, y_1, u_1, y_2, u_2\)"):
        load_policy(path)


def test_the_export_face_computes_what_the_scripted_file_computes(tmp_path):
    for io in (PolicyIO(), io_of("valve_position", None, "incremental", 8.0, None)):
        path, actor, loc, scale = _export(tmp_path / f"{io.obs_kind}.pt", io)
        eager = exported_module(actor, loc, scale, Bounded(-1.0, 1.0, shape=(1,)), 1.0, io)
        obs = torch.randn(50, io.width) * torch.tensor(scale) + torch.tensor(loc)
        with torch.no_grad():
            assert torch.equal(eager(obs), load_policy(path)(obs))


# ----------------------------------------------------------------------------- bad config
@pytest.mark.parametrize(("obs", "action", "message"), [
    (ObsConfig(kind="sensor_fusion"), ActionConfig(), r"obs.kind must be one of \['paper', 'prev_command', "
                                                       r"'valve_position', 'history'\], got 'sensor_fusion'"),
    (ObsConfig(kind="history", k=0), ActionConfig(), r"obs.k must be a whole number >= 1 .*got 0"),
    (ObsConfig(kind="history", k=None), ActionConfig(), r"obs.k must be a whole number >= 1 .*got None"),
    (ObsConfig(kind="paper", k=3), ActionConfig(), r"obs.k applies to obs=history only"),
    (ObsConfig(), ActionConfig(kind="jerk"), r"action.kind must be one of \['absolute', 'incremental', "
                                             r"'residual_pi'\], got 'jerk'"),
    (ObsConfig(), ActionConfig(kind="incremental", delta_max=0.0), r"action.delta_max must be > 0 .*got 0.0"),
    (ObsConfig(), ActionConfig(kind="incremental", delta_max=None), r"action.delta_max must be > 0 .*got None"),
    (ObsConfig(), ActionConfig(kind="residual_pi", delta_max=-1.0, tau_c=20.0), r"action.delta_max must be > 0"),
    (ObsConfig(), ActionConfig(kind="residual_pi", delta_max=5.0, tau_c=0.0), r"action.tau_c must be > 0 s"),
    (ObsConfig(), ActionConfig(kind="absolute", delta_max=5.0), r"action.delta_max applies to action=incremental"),
    (ObsConfig(), ActionConfig(kind="incremental", delta_max=5.0, tau_c=5.0), r"action.tau_c applies to "
                                                                               r"action=residual_pi only"),
])
def test_bad_obs_and_action_configs_name_the_key(obs, action, message):
    with pytest.raises(ConfigError, match=message):
        policy_io(obs, action, PlantConfig())


def test_residual_pi_on_a_plant_without_delay_needs_a_tau_c():
    with pytest.raises(ConfigError, match=r"action.tau_c must be > 0 s"):
        policy_io(ObsConfig(), ActionConfig(kind="residual_pi", delta_max=5.0, tau_c=None), PlantConfig(L=0.0))


def test_a_policy_file_without_a_valve_declaration_is_read_on_any_valve(tmp_path):
    """Files from before valve_clip and valve_boundary were declared: nothing to compare, no warning."""
    from valve_torchrl.controllers.policy import valve_mismatch

    path, *_ = _export(tmp_path / "policy.pt", PolicyIO())
    ctrl = PolicyController(load_policy(path))
    assert not hasattr(ctrl.module, "valve_clip")
    assert valve_mismatch(ctrl, True, "stick") is None and valve_mismatch(ctrl, False, "zero") is None
    assert valve_mismatch(PID(1.0, 0.01, 0.0, 0.0114, 1.0), False, "zero") is None  # no policy file
