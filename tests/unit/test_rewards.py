"""Reward families (SPEC section 2) by hand, through the env, and the reward transforms of
``make_env`` (scaling, clipping, the episode return of the raw reward)."""

from __future__ import annotations

import functools

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

import valve_torchrl.config as vconfig
from valve_torchrl.config import EnvConfig, RewardConfig
from valve_torchrl.envs import ValveEnv
from valve_torchrl.envs.rewards import reward
from valve_torchrl.envs.transforms import make_env
from valve_torchrl.plant.signals import Disturbances, HeldGaussian

K, T = 3.8163, 156.46
REWARDS = sorted(p.stem for p in (vconfig.CONF_DIR / "reward").glob("*.yaml"))


@functools.cache
def reward_option(name: str) -> RewardConfig:
    """``conf/reward/<name>.yaml`` as the training app composes it (its defaults list resolved)."""
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(vconfig.CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="train", overrides=[f"reward={name}"])
        return OmegaConf.to_object(cfg.reward)
    finally:
        GlobalHydra.instance().clear()


def run(cfg: RewardConfig, y, e):
    f64 = dict(dtype=torch.float64)
    return reward(cfg, torch.tensor(y, **f64), torch.tensor(e, **f64))


# ----------------------------------------------------------------------------- by hand
Y_IN = 50.0  # a flow in range, for the error tables

# (e, expected): discrete, delta = 1: 10 strictly inside, -1 on the boundary and outside.
DISCRETE = [(0.0, 10.0), (0.5, 10.0), (-0.999, 10.0), (1.0, -1.0), (-1.0, -1.0), (1.001, -1.0),
            (-3.0, -1.0), (80.0, -1.0)]
# hybrid, lam = 0.1: 1/(|e| + 0.1): 10 at e = 0, 2 at |e| = 0.4, 0.5 at |e| = 1.9, 1/80.1 at 80.
HYBRID = [(0.0, 10.0), (0.4, 2.0), (-0.4, 2.0), (1.9, 0.5), (-1.9, 0.5), (9.9, 0.1), (80.0, 1 / 80.1)]
# continuous, e_scale = 10: -|e|/10.
CONTINUOUS = [(0.0, 0.0), (2.5, -0.25), (-2.5, -0.25), (-5.0, -0.5), (30.0, -3.0)]


@pytest.mark.parametrize(
    ("kind", "table"), [("discrete", DISCRETE), ("hybrid", HYBRID), ("continuous", CONTINUOUS)]
)
def test_reward_by_hand_in_range(kind, table):
    es, expected = zip(*table, strict=True)
    for cfg in (RewardConfig(kind=kind), reward_option(kind)):
        r, out = run(cfg, [Y_IN] * len(es), list(es))
        torch.testing.assert_close(r, torch.tensor(expected, dtype=torch.float64), rtol=1e-12, atol=1e-12)
        assert not bool(out.any())


def test_hybrid_maximum_is_ten_at_zero_error():
    e = torch.arange(-5000, 5001, dtype=torch.float64) / 1000  # includes e = 0 exactly
    r, _ = reward(RewardConfig(kind="hybrid"), torch.full_like(e, Y_IN), e)
    assert float(r.max()) == pytest.approx(10.0, rel=1e-12)
    assert float(e[r.argmax()]) == 0.0
    assert bool((r <= 10.0).all())


# (y, out of range): the flow must lie in (0, max_flow], max_flow = 200.
RANGE = [(0.0, True), (-1e-9, True), (-5.0, True), (1e-9, False), (21.0, False), (200.0, False),
         (200.0 + 1e-9, True), (250.0, True)]


@pytest.mark.parametrize("kind", ["discrete", "hybrid", "continuous"])
def test_out_of_range_penalty_and_termination_flag(kind):
    ys, flags = zip(*RANGE, strict=True)
    cfg = RewardConfig(kind=kind)
    r, out = run(cfg, list(ys), [0.0] * len(ys))
    assert out.tolist() == list(flags)
    in_range = {"discrete": 10.0, "hybrid": 10.0, "continuous": 0.0}[kind]
    expected = [-100.0 if f else in_range for f in flags]
    torch.testing.assert_close(r, torch.tensor(expected, dtype=torch.float64), rtol=0, atol=1e-12)


def test_non_default_parameters():
    cfg = RewardConfig(kind="discrete", delta=0.25, max_flow=120.0, penalty=-7.0)
    r, out = run(cfg, [50.0, 50.0, 50.0, 120.0, 120.5], [0.2, 0.25, -0.3, 0.0, 0.0])
    assert r.tolist() == [10.0, -1.0, -1.0, 10.0, -7.0] and out.tolist() == [False] * 4 + [True]
    r, _ = run(RewardConfig(kind="hybrid", lam=0.5), [50.0, 50.0], [0.0, 1.5])
    torch.testing.assert_close(r, torch.tensor([2.0, 0.5], dtype=torch.float64), rtol=1e-12, atol=0)
    r, _ = run(RewardConfig(kind="continuous", e_scale=4.0), [50.0], [-2.0])
    torch.testing.assert_close(r, torch.tensor([-0.5], dtype=torch.float64), rtol=1e-12, atol=0)


# The dead band d = 1 (reward.deadband): every family reads max(|e| - 1, 0). hybrid: 10 for |e| <= 1,
# then 1/(|e| - 1 + 0.1): 2 at |e| = 1.4, 0.5 at 2.9; discrete: 10 for |e| < 2; continuous: -(|e| - 1)/10.
DEADBAND = {
    "hybrid": [(0.0, 10.0), (0.7, 10.0), (-1.0, 10.0), (1.4, 2.0), (-1.4, 2.0), (2.9, 0.5), (81.0, 1 / 80.1)],
    "discrete": [(0.0, 10.0), (1.5, 10.0), (-1.999, 10.0), (2.0, -1.0), (-2.5, -1.0)],
    "continuous": [(0.0, 0.0), (-0.9, 0.0), (3.5, -0.25), (-3.5, -0.25)],
}


@pytest.mark.parametrize("kind", sorted(DEADBAND))
def test_deadband_by_hand(kind):
    es, expected = zip(*DEADBAND[kind], strict=True)
    r, out = run(RewardConfig(kind=kind, deadband=1.0), [Y_IN] * len(es), list(es))
    torch.testing.assert_close(r, torch.tensor(expected, dtype=torch.float64), rtol=1e-12, atol=1e-12)
    assert not bool(out.any())
    # Out of range the penalty stands, whatever the band
    r, out = run(RewardConfig(kind=kind, deadband=1.0), [250.0, -1.0], [0.0, 0.5])
    assert r.tolist() == [-100.0, -100.0] and out.tolist() == [True, True]


def test_deadband_zero_is_todays_reward_bit_for_bit():
    e = torch.linspace(-30, 30, 2001, dtype=torch.float64)
    y = torch.full_like(e, Y_IN)
    for kind in ("discrete", "hybrid", "continuous", "hybrid_max"):
        r0, _ = reward(RewardConfig(kind=kind), y, e)
        expected = {"discrete": torch.where(e.abs() < 1.0, 10.0, -1.0).double(), "hybrid": 1.0 / (e.abs() + 0.1),
                    "continuous": -e.abs() / 10.0, "hybrid_max": 1.0 / e.abs().clamp(min=0.1)}[kind]
        assert torch.equal(r0, expected)


def test_negative_deadband_is_refused_naming_the_key():
    with pytest.raises(vconfig.ConfigError, match=r"reward\.deadband"):
        vconfig.validate_reward(RewardConfig(deadband=-0.5))


def test_reward_keeps_shape_and_dtype():
    y = torch.full((4, 3), 50.0, dtype=torch.float32)
    e = torch.zeros(4, 3, dtype=torch.float32)
    for kind in ("discrete", "hybrid", "continuous"):
        r, out = reward(RewardConfig(kind=kind), y, e)
        assert r.shape == (4, 3) and r.dtype == torch.float32 and out.dtype == torch.bool


def test_unknown_kind_is_a_value_error_naming_the_key():
    with pytest.raises(ValueError, match=r"reward\.kind must be one of"):
        run(RewardConfig(kind="sparse"), [50.0], [0.0])


@pytest.mark.parametrize("name", REWARDS)
def test_reward_options_carry_the_papers_constants(name):
    cfg = reward_option(name)
    assert (cfg.lam, cfg.delta, cfg.penalty, cfg.max_flow) == (0.1, 1.0, -100.0, 200.0)
    assert cfg.kind in ("discrete", "hybrid", "continuous")


# ----------------------------------------------------------------------------- through the env
def _fixed(B, value):
    return lambda td: td.set("action", torch.full((B, 1), float(value)))


@pytest.mark.parametrize("kind", ["discrete", "hybrid", "continuous"])
def test_env_reward_is_the_family_of_the_observed_error(kind):
    B, N = 6, 40
    env = ValveEnv(batch_size=[B], reward_cfg=RewardConfig(kind=kind),
                   disturbances=Disturbances(reference=HeldGaussian(sigma=0.5)), seed=4)
    g = torch.Generator().manual_seed(0)
    acts = -0.9 + 0.6 * torch.rand(N, B, generator=g)
    td = env.reset()
    for a in acts:
        nxt = env.step(td.set("action", a[:, None]))["next"]
        e = env._last_e  # float64 error against the reference the agent sees (with its noise)
        ae = e.abs()
        expected = {"discrete": torch.where(ae < 1.0, 10.0, -1.0).double(), "hybrid": 1.0 / (ae + 0.1),
                    "continuous": -ae / 10.0}[kind]
        torch.testing.assert_close(nxt["reward"][:, 0].double(), expected, rtol=1e-6, atol=1e-6)
        torch.testing.assert_close(nxt["observation"][:, 1].double(), e, rtol=1e-6, atol=1e-4)
        assert not bool(nxt["terminated"].any())
        td = nxt.exclude("reward", "done", "terminated", "truncated")


def test_env_reward_reads_the_error_beyond_the_deadband():
    B, N, d = 6, 40, 2.0
    env = ValveEnv(batch_size=[B], reward_cfg=RewardConfig(kind="hybrid", deadband=d), seed=4)
    g = torch.Generator().manual_seed(0)
    td = env.reset()
    inside = 0
    for a in -0.9 + 1.8 * torch.rand(N, B, generator=g):
        nxt = env.step(td.set("action", a[:, None]))["next"]
        ae = env._last_e.abs()
        inside += int((ae <= d).sum())
        expected = torch.where(ae <= d, 10.0, 1.0 / (ae - d + 0.1)).double()
        torch.testing.assert_close(nxt["reward"][:, 0].double(), expected, rtol=1e-6, atol=1e-6)
        td = nxt.exclude("reward", "done", "terminated", "truncated")
    assert inside > 0  # the band was visited (the episodes start with |e| up to 80)


def test_env_flow_above_max_flow_is_penalised_and_terminates():
    # k = 10, T = 10 s, full open: the valve slips to 96.476 %, the flow heads for 965 and passes
    # max_flow = 200 within a few seconds of the 2.5 s delay.
    B = 3
    env = ValveEnv(batch_size=[B], k=10.0, T=10.0, seed=0)
    ro = env.rollout(60, policy=_fixed(B, 1.0), break_when_any_done=False)
    nxt = ro["next"]
    y = nxt["observation"][..., 0]
    first = (y > 200.0).float().argmax(1)
    for b in range(B):
        j = int(first[b])
        assert j >= 2, "the delay keeps the flow at y0 for the first 2 s"
        assert float(nxt["reward"][b, j, 0]) == -100.0
        assert bool(nxt["terminated"][b, j, 0]) and bool(nxt["done"][b, j, 0])
        assert not bool(nxt["truncated"][b, j, 0])
        assert not bool(nxt["terminated"][b, :j].any())
        assert bool((nxt["reward"][b, :j] > 0).all())
    # break_when_any_done (the default) stops the rollout at the first termination.
    env2 = ValveEnv(batch_size=[B], k=10.0, T=10.0, seed=0)
    assert env2.rollout(60, policy=_fixed(B, 1.0)).shape[1] == int(first.min()) + 1


def test_env_flow_at_or_below_zero_is_penalised_and_terminates():
    # A constant -1000 on the measured flow: the agent sees y <= 0 at the first step.
    B = 4
    env = ValveEnv(batch_size=[B], disturbances=Disturbances(plant_output=HeldGaussian(mean=-1000.0)),
                   seed=1)
    td = env.reset()
    assert bool((td["observation"][:, 0] < 0).all())
    nxt = env.step(td.set("action", torch.zeros(B, 1)))["next"]
    assert nxt["reward"].flatten().tolist() == [-100.0] * B
    assert bool(nxt["terminated"].all()) and bool(nxt["done"].all()) and not bool(nxt["truncated"].any())


# ----------------------------------------------------------------------------- transforms
def _transformed(reward_cfg: RewardConfig, B=4, k=K, Tc=T, seed=3, high=80):
    return make_env(EnvConfig(num_envs=B, reference_high=high), reward_cfg, plant_kind="foptd", k=k, T=Tc, L=2.5, f_s=8.4,
                    f_d=3.524, sim_dt=0.1, agent_dt=1.0, seed=seed)


def _paired_rollouts(cfg: RewardConfig, N=50, value=-0.5, **kw):
    raw = _transformed(RewardConfig(kind=cfg.kind), **kw)
    out = _transformed(cfg, **kw)
    B = out.batch_size[0]
    return (raw.rollout(N, policy=_fixed(B, value), break_when_any_done=False),
            out.rollout(N, policy=_fixed(B, value), break_when_any_done=False))


@pytest.mark.parametrize("scale", [0.01, 0.1, 10.0, 100.0])
def test_reward_scaling_is_exactly_scale_times_raw(scale):
    raw, scaled = _paired_rollouts(RewardConfig(scale=scale))
    r_raw, r = raw["next", "reward"], scaled["next", "reward"]
    assert torch.equal(r, r_raw * torch.tensor(scale, dtype=torch.float32))
    torch.testing.assert_close(r.double(), scale * r_raw.double(), rtol=1e-6, atol=0)
    # The episode return is of the raw reward (as the paper plots it), whatever the scaling.
    assert torch.equal(scaled["next", "episode_reward"], raw["next", "episode_reward"])
    torch.testing.assert_close(scaled["next", "episode_reward"][:, :, 0].double(),
                               r_raw[:, :, 0].double().cumsum(1), rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("name", [n for n in REWARDS if n.startswith("hybrid_")])
def test_reward_transform_from_each_option(name):
    cfg = reward_option(name)
    raw, out = _paired_rollouts(cfg, N=20)
    r_raw, r = raw["next", "reward"], out["next", "reward"]
    if cfg.clip is not None:
        assert torch.equal(r, r_raw.clamp(cfg.clip[0], cfg.clip[1]))
    else:
        torch.testing.assert_close(r.double(), cfg.scale * r_raw.double(), rtol=1e-6, atol=0)
    assert torch.equal(out["next", "episode_reward"], raw["next", "episode_reward"])


def test_reward_clipping_clips_and_the_return_stays_raw():
    # Hybrid rewards lie in (0, 10]: clipping to [0, 1] caps those near the reference; the -100
    # out-of-range penalty is clipped to 0. Reset levels in [21, 22) (reference_high = 1) start
    # within 1 of the reference (rewards above 1 while the delay holds the flow), then k = 10,
    # T = 10 s and full open take the flow out of range.
    raw, clipped = _paired_rollouts(RewardConfig(clip=[0.0, 1.0]), N=30, value=1.0, k=10.0, Tc=10.0,
                                    B=8, high=1)
    r_raw, r = raw["next", "reward"], clipped["next", "reward"]
    assert bool((r_raw == -100.0).any()) and bool((r_raw > 1.0).any())
    assert torch.equal(r, r_raw.clamp(0.0, 1.0))
    assert float(r.min()) >= 0.0 and float(r.max()) <= 1.0
    assert torch.equal(clipped["next", "terminated"], raw["next", "terminated"])
    assert torch.equal(clipped["next", "episode_reward"], raw["next", "episode_reward"])


def test_episode_reward_resets_with_the_episode():
    # Over two 150-step episodes (auto-reset in between), the return restarts from the first reward.
    env = _transformed(RewardConfig(), B=2)
    ro = env.rollout(300, policy=_fixed(2, -0.5), break_when_any_done=False)
    r, ret = ro["next", "reward"][..., 0].double(), ro["next", "episode_reward"][..., 0].double()
    assert bool(ro["next", "truncated"][:, 149].all())
    torch.testing.assert_close(ret[:, :150], r[:, :150].cumsum(1), rtol=1e-5, atol=1e-4)
    torch.testing.assert_close(ret[:, 150:], r[:, 150:].cumsum(1), rtol=1e-5, atol=1e-4)
