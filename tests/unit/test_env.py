"""``ValveEnv`` (SPEC section 2, "RL agent"): specs, defaults, agreement with the evaluation loop,
resets, per-env parameters, seeding and bad input.

Float64 handles. The tensordicts the env returns are float32 (TorchRL's usual dtype), which is too
coarse for a 1e-9 comparison of trajectories. The env's own float64 state is

- ``env.engine.y_now()``: the process output (flow) at the current sample instant, before any
  output disturbance (with ``noise=none`` it is exactly the observed ``y``);
- ``env.reference``: the reference drawn at reset, ``(B,)``;
- ``env.engine.x``: the valve position; ``env.engine.c[:, 0]``: the error integral;
- ``env.command.command``: the command (%) the valve saw over the last agent step;
- ``env._last_y``, ``env._last_e``: the observed flow (with output noise) and error, and
  ``env._drawn``: the episode's noise draws (private, read only where a test needs them).

The trajectory tests read those (and check the float32 observation against them).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import scipy.stats
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf
from tensordict import TensorDict
from torch import nn
from torchrl.envs.utils import check_env_specs

import valve_torchrl.config as vconfig
from valve_torchrl.config import EnvConfig, RewardConfig
from valve_torchrl.controllers.base import ERROR_INTEGRATOR
from valve_torchrl.controllers.policy import PolicyController
from valve_torchrl.envs import ValveEnv, command_to_action
from valve_torchrl.envs.transforms import make_env
from valve_torchrl.plant.loop import Controller, LoopEngine, Plant
from valve_torchrl.plant.signals import Disturbances, HeldGaussian, Waveform
from valve_torchrl.simulation import make_disturbances, simulate

K, T = 3.8163, 156.46
FS_NOM, FD_NOM = 8.4, 3.524

GRADES = sorted(p.stem for p in (vconfig.CONF_DIR / "grade").glob("*.yaml"))
NOISES = sorted(p.stem for p in (vconfig.CONF_DIR / "noise").glob("*.yaml"))
REWARDS = sorted(p.stem for p in (vconfig.CONF_DIR / "reward").glob("*.yaml"))


# ----------------------------------------------------------------------------- config helpers
@functools.cache
def option(group: str, name: str):
    """``conf/<group>/<name>.yaml`` as the training app composes it (defaults lists resolved)."""
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(vconfig.CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="train", overrides=[f"{group}={name}"])
        return OmegaConf.to_object(cfg[group])
    finally:
        GlobalHydra.instance().clear()


def grade_params(name: str) -> dict:
    g = option("grade", name)
    return {"L": g.L, "f_s": FS_NOM * g.friction, "f_d": FD_NOM * g.friction}


def env_from_options(grade: str, noise: str, reward: str, B: int, episode_steps: int = 2, seed: int = 0):
    """A ValveEnv of a grade x noise x reward option; vibration runs at sim_dt = 2 ms."""
    n = option("noise", noise)
    sim_dt = 0.002 if n.vibration is not None else 0.1
    return ValveEnv(batch_size=[B], **grade_params(grade), sim_dt=sim_dt, agent_dt=1.0,
                    episode_steps=episode_steps, reward_cfg=option("reward", reward),
                    disturbances=make_disturbances(n), seed=seed)


def step_actions(env: ValveEnv, actions: torch.Tensor):
    """Reset, then ``env.step`` through ``actions`` ``(N, B)`` (no auto-reset).

    Returns the float64 flows ``(N+1, B)`` at the sample instants 0..N (``env.engine.y_now()``)
    and the list of the N step tensordicts' ``next`` parts.
    """
    td = env.reset()
    ys, nexts = [env.engine.y_now().clone()], []
    for a in actions:
        td = env.step(td.set("action", a[:, None].to(torch.float32)))
        nexts.append(td["next"].clone())
        ys.append(env.engine.y_now().clone())
        td = td["next"].exclude("reward", "done", "terminated", "truncated")
    return torch.stack(ys), nexts


def place(env: ValveEnv, y0: torch.Tensor, ref: torch.Tensor) -> None:
    """Put an env (already reset) at rest at flow ``y0`` with reference ``ref`` (float64, ``(B,)``).

    Test-only: writes the env's internal state, so that envs whose resets drew different levels
    start alike. The env's own reset does the same (``engine.reset`` at the drawn levels).
    """
    env.reference = ref.clone()
    env.engine.reset(y0, ref)
    env.t_step.zero_()


def gen_actions(N: int, B: int, lo: float, hi: float, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return lo + (hi - lo) * torch.rand(N, B, generator=g, dtype=torch.float32)


# ----------------------------------------------------------------------------- specs
# The full cube (8 grades x 6 noises x 8 rewards x 2 batch sizes = 768 checks) takes about 35 s on
# 2 cores, so the default run takes two faces of it, every grade x reward with noise=none and
# every noise x reward on the nominal grade (208 checks, about 8 s); the rest of the cube is
# marked slow (`make test-all`).
FACES = sorted({(g, "none", r) for g in GRADES for r in REWARDS}
               | {("nominal", n, r) for n in NOISES for r in REWARDS})
CUBE = [
    pytest.param(g, n, r, marks=() if (g, n, r) in FACES else pytest.mark.slow)
    for g in GRADES for n in NOISES for r in REWARDS
]


@pytest.mark.parametrize("B", [1, 8])
@pytest.mark.parametrize(("grade", "noise", "reward"), CUBE)
def test_specs_every_grade_noise_reward(grade, noise, reward, B):
    # episode_steps=2 < the 3-step check rollout, so "both" also runs TorchRL's auto-reset path.
    env = env_from_options(grade, noise, reward, B)
    check_env_specs(env, break_when_any_done="both")


# make_env's transforms depend on the reward option (scaling or clipping); the noise only passes
# through. Every reward with noise=none and every noise with the hybrid reward run by default.
TRANSFORMED = [
    pytest.param(n, r, marks=() if n == "none" or r == "hybrid" else pytest.mark.slow)
    for n in NOISES for r in REWARDS
]


@pytest.mark.parametrize("B", [1, 8])
@pytest.mark.parametrize(("noise", "reward"), TRANSFORMED)
def test_specs_transformed_env(noise, reward, B):
    n = option("noise", noise)
    sim_dt = 0.002 if n.vibration is not None else 0.1
    env = make_env(EnvConfig(num_envs=B, episode_steps=2), option("reward", reward), plant_kind="foptd",
                   k=K, T=T, **grade_params("nominal"), sim_dt=sim_dt, agent_dt=1.0,
                   disturbances=make_disturbances(n), seed=1)
    check_env_specs(env, break_when_any_done="both")


def test_specs_per_env_grades_and_other_plant_kinds():
    params = [grade_params(g) for g in GRADES]
    per_env = {key: [p[key] for p in params] for key in ("L", "f_s", "f_d")}
    check_env_specs(ValveEnv(batch_size=[len(GRADES)], **per_env, episode_steps=2, seed=0),
                    break_when_any_done="both")
    for kind in ("perturbation", "foptd_perturbed"):
        check_env_specs(ValveEnv(batch_size=[3], plant_kind=kind, episode_steps=2, seed=0))


# ----------------------------------------------------------------------------- defaults
@pytest.mark.parametrize("B", [1, 4])
def test_default_construction_is_the_nominal_grade_VI_plant(B):
    env = ValveEnv(batch_size=[B], seed=0)
    assert (env.sim_dt, env.agent_dt, env.substeps, env.episode_steps) == (0.1, 1.0, 10, 150)
    assert env.reward_cfg.kind == "hybrid"
    f64 = dict(dtype=torch.float64)
    torch.testing.assert_close(env.plant.f_s, torch.full((B,), 8.4, **f64), rtol=0, atol=0)
    torch.testing.assert_close(env.plant.f_d, torch.full((B,), 3.524, **f64), rtol=0, atol=0)
    torch.testing.assert_close(env.plant.dc_gain(), torch.full((B,), K, **f64), rtol=1e-12, atol=0)
    proc = env.plant.process
    assert proc.m.expand(B).tolist() == [25] * B  # L = 2.5 s = 25 whole steps of 0.1 s
    torch.testing.assert_close(proc.Phi.flatten(), torch.tensor([math.exp(-0.1 / T)], **f64), rtol=1e-12, atol=0)
    td = env.reset()
    torch.testing.assert_close(td["plant_params"], torch.tensor([[2.5, 8.4, 3.524]]).expand(B, 3))
    # Zero action = u = 50 %: the valve slips at once to 50 - fD; the flow feels it 2.5 s later,
    # so it is unchanged at t = 1 s and 2 s (to rounding) and has moved at t = 3 s.
    ys, _ = step_actions(env, torch.zeros(3, B))
    torch.testing.assert_close(ys[1], ys[0], rtol=1e-13, atol=0)
    torch.testing.assert_close(ys[2], ys[0], rtol=1e-13, atol=0)
    assert bool((ys[3] > ys[0]).all())
    torch.testing.assert_close(env.engine.x, torch.full((B,), 50.0 - 3.524, **f64), rtol=0, atol=1e-12)


def test_default_episode_truncates_at_150_steps():
    # Zero action holds u = 50 %: from any y0 in (21, 101) the valve slips once to 46.476 % and the
    # flow moves monotonically (first order, delayed) towards 3.8163 * 46.476 = 177.4 < 200: it
    # provably stays in (0, 200], so the episode can only end by truncation.
    B = 4
    env = ValveEnv(batch_size=[B], seed=11)

    def hold(td):
        return td.set("action", torch.zeros(B, 1))

    ro = env.rollout(400, policy=hold)
    assert ro.shape == (B, 150)
    nxt = ro["next"]
    assert bool(nxt["truncated"][:, -1].all()) and not bool(nxt["truncated"][:, :-1].any())
    assert not bool(nxt["terminated"].any())
    assert bool(nxt["done"][:, -1].all()) and not bool(nxt["done"][:, :-1].any())
    y = nxt["observation"][..., 0]
    assert float(y.min()) > 21.0 and float(y.max()) < 177.5
    assert float(nxt["reward"].min()) > 0.0  # hybrid, in range: 1 / (|e| + 0.1)


# ----------------------------------------------------------------------------- env == evaluation loop
class Replay(Controller):
    """A sampled controller (every ``dt`` s, 1 s as the agent) that plays a fixed command sequence,
    one per sample instant.

    It carries the error integrator as its pre-filter only so that the engine's ``c`` is the same
    observable as the env's; the commands do not depend on it.
    """

    prefilter = ERROR_INTEGRATOR

    def __init__(self, commands: torch.Tensor, dt: float = 1.0):  # (N, B), %
        self.dt, self.commands, self.calls = float(dt), commands, 0

    def initial_state(self, r0, y0, u0):
        return torch.zeros(r0.shape[0], 1, dtype=r0.dtype)

    def output(self, c, r_seen, y_meas):
        j = min(self.calls, self.commands.shape[0] - 1)
        self.calls += 1
        return self.commands[j][:, None].expand_as(r_seen)


def stepwise_reference(h, L, fS, fD, y0, r, commands, every):
    """SPEC section 1 step by step, in plain Python: exact fractional-delay FOPTD + stiction valve."""
    m = int(math.floor(L / h + 1e-9))
    d = L - m * h
    d = 0.0 if d < 1e-9 * h else d
    a = math.exp(-h / T)
    b0, b1 = K * (1 - math.exp(-(h - d) / T)), K * (math.exp(-(h - d) / T) - a)
    x = y0 / K
    hist = [x] * (m + 2)
    y, ie, ys, ies = y0, 0.0, [], []
    for n in range(len(commands) * every + 1):
        if n % every == 0:
            ys.append(y), ies.append(ie)
            if n // every == len(commands):
                break
            u = min(max(commands[n // every], 0.0), 100.0)
        ie += h * (r - y)
        e = u - x
        if e > fS:
            x = u - fD
        elif e < -fS:
            x = u + fD
        x = min(max(x, 0.0), 100.0)
        hist.append(x)
        y = a * y + b0 * hist[-1 - m] + b1 * hist[-2 - m]
    return np.array(ys), np.array(ies)


CASES = [(2.5, 8.4, 3.524), (0.025, 8.4, 3.524), (1.55, 4.2, 1.762), (0.0, 0.0, 0.0)]


@pytest.mark.parametrize(("h", "agent_dt", "N"), [(0.1, 1.0, 60), (0.1, 0.1, 200), (0.02, 0.5, 60)])
def test_env_matches_loop_engine_and_stepwise_reference(h, agent_dt, N):
    every = round(agent_dt / h)
    Ls, fSs, fDs = (list(v) for v in zip(*CASES, strict=True))
    B = len(CASES)
    env = ValveEnv(batch_size=[B], L=Ls, f_s=fSs, f_d=fDs, sim_dt=h, agent_dt=agent_dt, seed=5)
    # Actions in [-0.9, -0.1]: u in [5, 45] %, the flow stays within (0, 200) (no termination).
    actions = gen_actions(N, B, -0.9, -0.1, seed=1)
    env.reset()
    y0, ref = env.engine.y_now().clone(), env.reference.clone()
    env.set_seed(5)
    ys, nexts = step_actions(env, actions)
    torch.testing.assert_close(ys[0], y0, rtol=0, atol=0)  # the same seed draws the same reset
    commands = 50.0 * (actions.to(torch.float64) + 1.0)

    plant = Plant.build("foptd", K, T, torch.tensor(Ls), torch.tensor(fSs), torch.tensor(fDs), h, B)
    ctrl = Replay(commands, agent_dt)
    eng = LoopEngine(plant, ctrl, h)
    eng.reset(y0, ref)
    rec = eng.run(ref[:, None].expand(B, N * every + 1).clone())
    assert ctrl.calls == N + 1
    y_eng = rec.y[:, ::every].T  # (N+1, B): sample instants 0..N
    torch.testing.assert_close(ys, y_eng, rtol=1e-9, atol=0)
    # The error integral of the observation: h * sum of (r - y) over the simulator steps before.
    ie_eng = torch.cat([torch.zeros(B, 1, dtype=torch.float64),
                        torch.cumsum(h * (ref[:, None] - rec.y[:, : N * every]), 1)[:, every - 1 :: every]], 1).T
    obs = torch.stack([n["observation"] for n in nexts])  # (N, B, 3), float32
    torch.testing.assert_close(obs[..., 0].double(), y_eng[1:], rtol=1e-6, atol=0)
    torch.testing.assert_close(obs[..., 1].double(), ref - y_eng[1:], rtol=0, atol=1e-4)
    torch.testing.assert_close(obs[..., 2].double(), ie_eng[1:], rtol=1e-5, atol=1e-3)
    torch.testing.assert_close(env.engine.c[:, 0], ie_eng[-1], rtol=1e-9, atol=1e-9)
    for b, (L, fS, fD) in enumerate(CASES):
        y_ref, ie_ref = stepwise_reference(h, L, fS, fD, float(y0[b]), float(ref[b]), commands[:, b].tolist(), every)
        np.testing.assert_allclose(ys[:, b].numpy(), y_ref, rtol=1e-9, atol=0, err_msg=f"case {CASES[b]}")
        np.testing.assert_allclose(ie_eng[:, b].numpy(), ie_ref, rtol=1e-9, atol=1e-9, err_msg=f"case {CASES[b]}")


def test_env_noise_enters_where_the_evaluation_loop_puts_it():
    """With every placement active, the env equals ``LoopEngine.run(r + d_ref, d_in, d_out)`` fed
    the env's own per-episode draws (``env._drawn``, indexed from the episode's first step)."""
    N, h, every, B = 40, 0.1, 10, 4
    noise = Disturbances(reference=HeldGaussian(sigma=1.0), plant_input=HeldGaussian(sigma=3.0),
                         plant_output=HeldGaussian(sigma=0.5, rate_hz=None))
    env = ValveEnv(batch_size=[B], disturbances=noise, seed=21)
    actions = gen_actions(N, B, -0.9, -0.3, seed=2)
    td = env.reset()
    y0, ref = env.engine.y_now().clone(), env.reference.clone()
    d_ref, d_in, d_out = noise.at(env._drawn, torch.arange(N * every + 1), h)
    y_seen, y_true = [env._last_y.clone()], [env.engine.y_now().clone()]
    for a in actions:
        td = env.step(td.set("action", a[:, None]))["next"].exclude("reward", "done", "terminated", "truncated")
        y_seen.append(env._last_y.clone()), y_true.append(env.engine.y_now().clone())
    ctrl = Replay(50.0 * (actions.double() + 1.0))
    eng = LoopEngine(Plant.build("foptd", K, T, 2.5, 8.4, 3.524, h, B), ctrl, h)
    eng.reset(y0, ref)
    rec = eng.run(ref[:, None] + d_ref, d_in, d_out)
    torch.testing.assert_close(torch.stack(y_true), rec.y_true[:, ::every].T, rtol=1e-9, atol=0)
    torch.testing.assert_close(torch.stack(y_seen), rec.y[:, ::every].T, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(td["observation"][:, 0].double(), rec.y[:, -1], rtol=1e-6, atol=0)
    torch.testing.assert_close(td["observation"][:, 1].double(), ref + d_ref[:, -1] - rec.y[:, -1],
                               rtol=0, atol=1e-4)
    assert float((rec.y - rec.y_true).abs().max()) > 0.1  # the output noise did act


class QuantisedPI(nn.Module):
    """A closed-loop stand-in policy: ``u = 30 + 0.5 e + 0.005 int e`` in [0, 50] % (so the flow
    stays below 3.8163 * 50 < 200) on a 50/64 % grid, so that ``u -> a = u/50 - 1 -> 50 (a + 1)``
    is exact in float32 and both loops command the same %."""

    def forward(self, obs):
        u = 30.0 + 0.5 * obs[..., 1:2] + 0.005 * obs[..., 2:3]
        q = 50.0 / 64.0
        return (torch.round(u / q) * q).clamp(0.0, 50.0)


@pytest.mark.parametrize(("L", "fS", "fD"), [(2.5, 8.4, 3.524), (0.025, 0.84, 0.3524)])
def test_env_closed_loop_matches_evaluation_with_policy_controller(L, fS, fD):
    """The env's observation (y, e, int e) is what ``PolicyController`` feeds the same policy at
    evaluation time (``simulation.simulate``): the closed loops give the same flow."""
    N, h = 120, 0.1
    module = QuantisedPI()
    env = ValveEnv(batch_size=[1], L=L, f_s=fS, f_d=fD, seed=2)
    ys = []

    def policy(td):
        ys.append(float(env.engine.y_now()[0]))
        return td.set("action", command_to_action(module(td["observation"])))

    ro = env.rollout(N, policy=policy)
    assert ro.shape == (1, N)
    y0, ref = ys[0], float(env.reference[0])
    res = simulate(Plant.build("foptd", K, T, L, fS, fD, h, 1), PolicyController(module, dt=1.0),
                   Waveform.constant(ref), Disturbances(), h=h, duration=float(N), seed=0, y0=y0)
    y_eval = res.trace["y"][0, ::10]
    np.testing.assert_allclose(np.array(ys), y_eval, rtol=1e-9, atol=0)
    # ... and the valve moved (the comparison is not of two resting loops).
    assert np.ptp(res.trace["x"][0]) > 1.0


# ----------------------------------------------------------------------------- resets
def test_partial_reset_leaves_the_other_envs_untouched():
    B, N1, N2 = 6, 20, 130
    noise = Disturbances(reference=HeldGaussian(sigma=0.5), plant_input=HeldGaussian(sigma=2.0))
    kw = dict(batch_size=[B], disturbances=noise, seed=3)
    env, twin = ValveEnv(**kw), ValveEnv(**kw)
    acts = gen_actions(N1 + N2 + 20, B, -0.9, -0.4, seed=4)  # u in [5, 30] %: in range
    td, td_twin = env.reset(), twin.reset()
    keys = ("observation", "reference", "valve_position")

    def advance(e, t, a):
        t = e.step(t.set("action", a[:, None]))
        return t["next"].exclude("reward", "done", "terminated", "truncated"), t["next"]

    for a in acts[:N1]:
        td, _ = advance(env, td, a)
        td_twin, _ = advance(twin, td_twin, a)
    mask = torch.tensor([False, True, False, False, True, False])
    keep = ~mask
    # As a collector does: the carried tensordict plus "_reset" (TorchRL fills the envs that are
    # not reset from the input tensordict).
    td = env.reset(td.clone().set("_reset", mask[:, None]))
    for key in keys:
        assert torch.equal(td[key][keep], td_twin[key][keep]), key
    for name in ("z", "x", "c", "hist"):  # the float64 loop state of the kept envs
        assert torch.equal(getattr(env.engine, name)[keep], getattr(twin.engine, name)[keep]), name
    # The reset envs start at rest with a fresh integral: y = k x, int e = 0.
    assert not torch.equal(td["reference"][mask], td_twin["reference"][mask])
    torch.testing.assert_close(env.engine.y_now()[mask], K * env.engine.x[mask], rtol=1e-12, atol=0)
    assert bool((td["observation"][mask][:, 2] == 0).all())
    for i, a in enumerate(acts[N1:]):
        td, nxt = advance(env, td, a)
        td_twin, nxt_twin = advance(twin, td_twin, a)
        for key in keys:
            assert torch.equal(td[key][keep], td_twin[key][keep]), (key, i)
        assert not bool(nxt["terminated"].any())
        # Truncation counts from each env's own reset: the kept envs at 150, the reset ones later.
        total = N1 + i + 1
        assert nxt["truncated"][keep].flatten().tolist() == [total >= 150] * int(keep.sum())
        assert nxt["truncated"][mask].flatten().tolist() == [total - N1 >= 150] * int(mask.sum())
        assert torch.equal(nxt["truncated"][keep], nxt_twin["truncated"][keep])


def test_reset_levels_follow_the_authors_distribution():
    B = 20_000
    env = ValveEnv(batch_size=[B], seed=123)
    td = env.reset()
    ref, y0 = env.reference.numpy(), env.engine.y_now().numpy()
    np.testing.assert_allclose(td["reference"][:, 0].numpy(), ref, rtol=1e-6)
    np.testing.assert_allclose(td["observation"][:, 0].numpy(), y0, rtol=1e-6)
    for v in (ref, y0):
        assert v.min() >= 21.0 and v.max() < 101.0  # 20 + {1..80} + [0, 1)
        whole = np.floor(v).astype(int)
        counts = np.bincount(whole - 21, minlength=80)
        assert len(counts) == 80  # every value in 21..100
        assert scipy.stats.chisquare(counts).pvalue > 1e-3
        assert scipy.stats.kstest(v - whole, "uniform").pvalue > 1e-3
        assert abs(v.mean() - 61.0) < 4 * 23.1 / math.sqrt(B)  # mean 20 + 40.5 + 0.5, sd ~ 23.1
    assert abs(np.corrcoef(ref, y0)[0, 1]) < 4 / math.sqrt(B)
    # The loop starts at rest at y0: the valve at y0 / k.
    np.testing.assert_allclose(env.engine.x.numpy(), y0 / K, rtol=1e-12)


def test_reset_levels_honour_base_and_high():
    env = ValveEnv(batch_size=[4000], reference_base=0.0, reference_high=3, seed=1)
    env.reset()
    for v in (env.reference, env.engine.y_now()):
        assert sorted(torch.unique(torch.floor(v + 1e-9)).tolist()) == [1.0, 2.0, 3.0]



@pytest.mark.parametrize("clip", [True, False])
def test_a_rest_flow_above_the_valves_travel_rests_at_full_travel_when_it_clips(clip):
    """Gain 0.9: 100 % of travel holds a flow of 90 at rest, and about an eighth of the drawn rest
    flows (21..101) lie above it. A clipping valve rests at 100 % there (flow 90, the observation
    within its spec); an unclipped valve may sit past 100 %, at y0 / k as drawn. Partial resets too."""
    B, k = 2000, 0.9
    env = ValveEnv(batch_size=[B], k=k, seed=3, valve_clip=clip)
    draw = ValveEnv(batch_size=[B], seed=3)  # the same generator and draws at the default gain
    td = env.reset()
    draw.reset()
    y0 = draw.engine.y_now()
    above = y0 > 100.0 * k
    assert 100 < int(above.sum()) < 400
    want = torch.minimum(y0, torch.tensor(100.0 * k)) if clip else y0
    torch.testing.assert_close(env.engine.y_now(), want, rtol=1e-12, atol=1e-9)
    torch.testing.assert_close(env.engine.x, want / k, rtol=1e-12, atol=1e-9)
    assert torch.equal(env.reference, draw.reference)  # the reference is as drawn
    if clip:
        assert env.observation_spec["valve_position"].is_in(td["valve_position"])
        assert float(env.engine.x.max()) == 100.0
        mask = torch.zeros(B, dtype=torch.bool)
        mask[::2] = True
        env._reset(TensorDict({"_reset": mask[:, None]}, batch_size=[B]))
        assert float(env.engine.x.max()) <= 100.0 and bool((env.engine.x[mask] == 100.0).any())
    else:
        assert float(env.engine.x.max()) > 100.0


@pytest.mark.parametrize(("clip", "y0", "refused"), [(True, 95.0, True), (True, 90.0, False), (False, 95.0, False)])
def test_an_evaluation_cannot_start_a_clipping_valve_at_rest_past_its_travel(clip, y0, refused):
    """The evaluation's counterpart of the env's cap: at gain 0.9, y0 = 95 would rest the valve at 105.6 %
    (the loop used to start there, and a policy with memory saw a command the env never gives)."""
    from valve_torchrl.config import ConfigError
    from valve_torchrl.controllers.pid import PID

    h, k = 0.1, 0.9
    plant = Plant.build("foptd", k, 156.46, 2.5, 8.4, 3.524, h, 1, clip=clip)
    run = functools.partial(simulate, plant, PID(1.0, 0.01, 0.0, 0.0114, 1.0), Waveform.constant(y0),  # held at rest
                            Disturbances(), h=h, duration=5.0, seed=0, y0=y0)
    if refused:
        with pytest.raises(ConfigError, match=r"sim.y0: the loop starts at rest at y0 = 95 .* y0 / gain = 105.556 %, "
                                              r"past its travel \[0, 100\] %: start at most at gain x 100 = 90"):
            run()
    else:
        res = run()
        assert float(res.trace["x"][0][0]) == pytest.approx(y0 / k, rel=1e-12)


# ----------------------------------------------------------------------------- per-env parameters
def test_mixed_grades_in_one_batch_match_single_envs():
    params = [grade_params(g) for g in GRADES]
    B, N = len(params), 40
    batch = ValveEnv(batch_size=[B], **{key: [p[key] for p in params] for key in ("L", "f_s", "f_d")}, seed=0)
    acts = gen_actions(N, B, -0.9, -0.1, seed=8)
    td = batch.reset()
    torch.testing.assert_close(td["plant_params"],
                               torch.tensor([[p["L"], p["f_s"], p["f_d"]] for p in params], dtype=torch.float32))
    y0, ref = batch.engine.y_now().clone(), batch.reference.clone()
    singles = [ValveEnv(batch_size=[1], **p, seed=b) for b, p in enumerate(params)]
    tds = []
    for b, env in enumerate(singles):
        tds.append(env.reset())
        place(env, y0[b : b + 1], ref[b : b + 1])
    for a in acts:
        td = batch.step(td.set("action", a[:, None]))["next"]
        for b, env in enumerate(singles):
            tds[b] = env.step(tds[b].set("action", a[b : b + 1, None]))["next"]
            torch.testing.assert_close(env.engine.y_now(), batch.engine.y_now()[b : b + 1], rtol=1e-9, atol=0)
            torch.testing.assert_close(env.engine.x, batch.engine.x[b : b + 1], rtol=1e-9, atol=0)
            torch.testing.assert_close(env.engine.c, batch.engine.c[b : b + 1], rtol=1e-9, atol=1e-9)
            torch.testing.assert_close(tds[b]["reward"], td["reward"][b : b + 1], rtol=1e-5, atol=1e-6)
    # The grades did behave differently (same actions, different plants).
    assert len({round(float(v), 6) for v in batch.engine.x}) >= 4


# ----------------------------------------------------------------------------- seeding
def _rollout(env, N=30):
    acts = gen_actions(N, env.batch_size[0], -0.9, -0.2, seed=0)
    step = iter(acts)
    return env.rollout(N, policy=lambda td: td.set("action", next(step)[:, None]))


NOISY = Disturbances(reference=HeldGaussian(sigma=0.5), plant_input=HeldGaussian(sigma=2.0, rate_hz=None),
                     plant_output=HeldGaussian(sigma=0.3))


def test_same_seed_same_rollout_different_seed_differs():
    a = _rollout(ValveEnv(batch_size=[4], disturbances=NOISY, seed=7))
    b = _rollout(ValveEnv(batch_size=[4], disturbances=NOISY, seed=7))
    c = _rollout(ValveEnv(batch_size=[4], disturbances=NOISY, seed=8))
    assert bool((a == b).all())
    assert not torch.equal(a["reference"], c["reference"])
    assert not torch.equal(a["next", "observation"], c["next", "observation"])
    # set_seed reseeds the env's own generator: the same rollout as constructing with that seed.
    d_env = ValveEnv(batch_size=[4], disturbances=NOISY, seed=99)
    d_env.set_seed(7)
    assert bool((_rollout(d_env) == a).all())


def test_env_never_touches_the_global_rng():
    torch.manual_seed(1234)
    state = torch.get_rng_state()
    env = ValveEnv(batch_size=[5], disturbances=NOISY, seed=3)
    td = env.reset()
    for _ in range(5):
        td = env.step(td.set("action", torch.full((5, 1), -0.5)))["next"]
    env.reset(TensorDict({"_reset": torch.tensor([[True], [False], [True], [False], [False]])}, batch_size=[5]))
    tenv = make_env(EnvConfig(num_envs=5), RewardConfig(scale=0.1), plant_kind="foptd", k=K, T=T, L=2.5,
                    f_s=8.4, f_d=3.524, sim_dt=0.1, agent_dt=1.0, disturbances=NOISY, seed=3)
    tenv.rollout(20, policy=lambda td: td.set("action", torch.full((5, 1), -0.5)), break_when_any_done=False)
    assert torch.equal(state, torch.get_rng_state())


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("input_noise", [False, True])  # the engine's whole-period path, and its chunks
def test_nan_action_is_a_clear_error_naming_action(input_noise):
    noise = Disturbances(plant_input=HeldGaussian(sigma=1.0)) if input_noise else None
    env = ValveEnv(batch_size=[3], seed=0, disturbances=noise)
    td = env.reset()
    env.step(td.set("action", torch.zeros(3, 1)))
    before = [t.clone() for t in (env.engine.z, env.engine.x, env.engine.c, env.engine.hist, env.t_step)]
    n_before = env.engine.n
    a = torch.tensor([[0.0], [float("nan")], [0.0]])
    with pytest.raises(FloatingPointError, match=r"action.*NaN.*\[1\]"):
        env.step(td.set("action", a))
    # Nothing was lost: the loop is where it was, and the next good action steps on from there.
    after = (env.engine.z, env.engine.x, env.engine.c, env.engine.hist, env.t_step)
    for b, c in zip(before, after, strict=True):
        torch.testing.assert_close(b, c, rtol=0, atol=0)
    assert env.engine.n == n_before
    nxt = env.step(td.set("action", torch.zeros(3, 1)))["next"]
    assert env.t_step.tolist() == [2, 2, 2] and env.engine.n == n_before + env.substeps
    assert bool(torch.isfinite(nxt["observation"]).all())


def test_out_of_range_action_is_clipped():
    B, N = 3, 25
    raw = gen_actions(N, B, -4.0, 4.0, seed=6)
    raw[0] = torch.tensor([1.5, -1.5, 7.0])
    env_raw, env_clip = ValveEnv(batch_size=[B], seed=9), ValveEnv(batch_size=[B], seed=9)
    td_r, td_c = env_raw.reset(), env_clip.reset()
    for a in raw:
        td_r = env_raw.step(td_r.set("action", a[:, None]))["next"]
        td_c = env_clip.step(td_c.set("action", a.clamp(-1.0, 1.0)[:, None]))["next"]
        torch.testing.assert_close(env_raw.command.command, 50.0 * (a.clamp(-1, 1).double() + 1), rtol=0, atol=0)
        for key in ("observation", "valve_position", "reward", "terminated"):
            assert torch.equal(td_r[key], td_c[key]), key
        assert float(td_r["valve_position"].min()) >= 0.0 and float(td_r["valve_position"].max()) <= 100.0
        td_r = td_r.exclude("reward", "done", "terminated", "truncated")
        td_c = td_c.exclude("reward", "done", "terminated", "truncated")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(L=-0.5), r"^L must be >= 0"),
        (dict(L=[2.5, -1.0], batch_size=[2]), r"^L must be >= 0"),
        (dict(L=[2.5, 1.0, 0.5], batch_size=[2]), r"^L must be a scalar or have one value per env"),
        (dict(L=float("nan")), r"^L must be >= 0"),
        (dict(f_s=-1.0, f_d=0.0), r"^f_s must be >= 0"),
        (dict(f_d=-0.1), r"^f_d must be >= 0"),
        (dict(f_s=2.0, f_d=3.0), r"^f_d must be <= f_s"),
        (dict(f_s=[8.4, 1.0], f_d=[3.524, 2.0], batch_size=[2]), r"^f_d must be <= f_s"),
        (dict(k=0.0), r"^k must be > 0"),
        (dict(T=0.0), r"^T must be > 0"),
        (dict(T=-156.46), r"^T must be > 0"),
        (dict(agent_dt=0.25), r"^agent\.dt = 0\.25 s must be a positive whole multiple of sim\.dt = 0\.1 s"),
        (dict(agent_dt=0.05), r"^agent\.dt = 0\.05 s must be a positive whole multiple of sim\.dt"),
        (dict(batch_size=[0]), r"^batch_size must be \(B,\) with B >= 1"),
        (dict(batch_size=[2, 3]), r"^batch_size must be \(B,\) with B >= 1"),
    ],
)
def test_invalid_parameters_are_value_errors_naming_the_key(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ValveEnv(**kwargs)


@pytest.mark.parametrize("sim_dt", [0.0, -0.1])
def test_nonpositive_sim_dt_is_a_value_error_naming_sim_dt(sim_dt):
    with pytest.raises(ValueError, match=r"^sim_dt must be > 0"):
        ValveEnv(sim_dt=sim_dt)


@pytest.mark.parametrize("episode_steps", [0, -5])
def test_nonpositive_episode_steps_is_a_value_error(episode_steps):
    with pytest.raises(ValueError, match=r"episode_steps"):
        ValveEnv(episode_steps=episode_steps)


def test_first_reset_may_be_partial():
    env = ValveEnv(batch_size=[3], disturbances=Disturbances(plant_input=HeldGaussian(sigma=1.0)), seed=0)
    td = env.reset(TensorDict({"_reset": torch.tensor([[True], [False], [True]])}, batch_size=[3]))
    assert bool((td["observation"][[0, 2], 0] > 21.0).all())
