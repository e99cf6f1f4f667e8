"""Wear costs in the reward (issue 15): ``reward.travel_weight``, ``reward.reversal_weight`` and
``reward.command_weight``, per agent step.

Reference: ``plant.metrics.compute_metrics`` on the episode's own trace (every simulator step's
command and valve position, recorded from the env's engine), which is what the evaluation reports
as ``valve_travel``, ``valve_reversals`` and ``control_tv``. The per-step costs summed over an
episode must equal those, and the reward must be the same env's reward without wear, minus them.
"""

from __future__ import annotations

import pytest
import torch

from valve_torchrl.config import ConfigError, RewardConfig
from valve_torchrl.envs import WEAR_KEYS, ValveEnv
from valve_torchrl.plant.metrics import compute_metrics
from valve_torchrl.plant.signals import Disturbances, HeldGaussian
from valve_torchrl.training.curriculum import run_training

WEIGHTS = dict(travel_weight=0.02, reversal_weight=0.5, command_weight=0.01)


def _episode(reward_cfg, seed=3, B=3, N=150, noise=True):
    """One episode of random actions; the engine's records of every simulator step, the outputs."""
    noise = Disturbances(plant_input=HeldGaussian(sigma=3.0, rate_hz=5.0)) if noise else Disturbances()
    env = ValveEnv(batch_size=[B], seed=seed, reward_cfg=reward_cfg, disturbances=noise)
    records, run = [], env.engine.run

    def recording_run(*args, **kwargs):
        rec = run(*args, **{**kwargs, "record": True})  # the whole trace, whatever the env needs
        records.append(rec)
        return rec

    env.engine.run = recording_run  # the test's window on the trace (the env records only with noise)
    td = env.reset()
    x0, u0 = env.engine.x.clone(), env.engine.u.clone()
    g = torch.Generator().manual_seed(seed)
    outs = []
    for _ in range(N):
        a = 0.6 * torch.rand(B, 1, generator=g) - 0.8  # u in [10, 40] %: the flow stays in range
        td = env.step(td.set("action", a))
        outs.append(td["next"].clone())
        td = td["next"].exclude("reward", "done", "terminated", "truncated", *WEAR_KEYS)
    return env, records, x0, u0, torch.stack(outs, 1)


@pytest.mark.parametrize("noise", [True, False])
def test_wear_summed_over_an_episode_is_compute_metrics_of_its_trace(noise):
    """With plant-input noise the valve also moves, and reverses, between sample instants (the env
    counts the step's trace); without, it moves only at them (the env counts the instant's values)."""
    env, records, x0, u0, out = _episode(RewardConfig(**WEIGHTS), noise=noise)
    x = torch.cat([r.x for r in records], 1)
    u = torch.cat([r.u for r in records], 1)
    zero = torch.zeros_like(x)
    m = compute_metrics(env.sim_dt, zero, zero, u, x, x0, u0)
    assert not bool(out["terminated"].any())
    torch.testing.assert_close(out["valve_travel"].sum(1)[:, 0].double(), m["valve_travel"], rtol=1e-5, atol=0)
    torch.testing.assert_close(out["valve_reversals"].sum(1)[:, 0].double(), m["valve_reversals"], rtol=0, atol=0)
    torch.testing.assert_close(out["command_change"].sum(1)[:, 0].double(), m["control_tv"], rtol=1e-5, atol=0)
    assert bool((m["valve_reversals"] > 5).all()) and bool((m["valve_travel"] > 50).all())  # not a resting valve


def test_the_reward_is_the_plain_reward_minus_the_weighted_wear():
    _, _, _, _, plain = _episode(RewardConfig())
    _, _, _, _, worn = _episode(RewardConfig(**WEIGHTS))
    assert not any(key in plain.keys() for key in WEAR_KEYS)  # off: no wear entries, no records
    torch.testing.assert_close(worn["observation"], plain["observation"], rtol=0, atol=0)  # same trajectory
    cost = (WEIGHTS["travel_weight"] * worn["valve_travel"] + WEIGHTS["reversal_weight"] * worn["valve_reversals"]
            + WEIGHTS["command_weight"] * worn["command_change"])
    torch.testing.assert_close(worn["reward"], plain["reward"] - cost, rtol=1e-5, atol=1e-5)
    assert float(cost.sum()) > 1.0


def test_wear_is_counted_from_each_envs_own_reset():
    """A partial reset starts the reset env's counts at its new rest state."""
    env = ValveEnv(batch_size=[2], seed=0, reward_cfg=RewardConfig(travel_weight=1.0))
    td = env.reset()
    td = env.step(td.set("action", torch.tensor([[-0.5], [-0.5]])))["next"]
    td = env.reset(td.exclude(*WEAR_KEYS).set("_reset", torch.tensor([[False], [True]])))
    assert td["valve_travel"][1].item() == 0.0
    x_rest = env.engine.x.clone()
    td = env.step(td.set("action", torch.tensor([[-0.5], [0.8]])))["next"]
    # env 0 holds its command (no move); env 1 moves once from its rest (at most 27 %) to 90 - fD %
    assert td["valve_travel"][0].item() == 0.0
    assert td["valve_travel"][1].item() == pytest.approx(abs(float(env.engine.x[1] - x_rest[1])), rel=1e-6)
    assert td["valve_travel"][1].item() > 1.0


@pytest.mark.parametrize("key", ["travel_weight", "reversal_weight", "command_weight"])
@pytest.mark.parametrize("value", ["-0.1", "nan", "inf"])
def test_a_bad_wear_weight_is_refused_naming_it_and_nothing_is_written(key, value, app_cfg, tmp_path):
    over = ["grade=I_1", "train.episodes=2", "env.num_envs=2", "agent.compile=false", "train.progress=false",
            "logger=none", f"reward.{key}={value}"]
    with pytest.raises(ConfigError, match=rf"^reward.{key} must be (a finite number )?>= 0 \(a wear cost, subtracted; 0: off\)"):
        run_training(app_cfg("train", over), tmp_path)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("key", ["travel_weight", "reversal_weight", "command_weight"])
def test_a_wear_weight_with_a_reward_clip_is_refused_naming_it_and_nothing_is_written(key, app_cfg, tmp_path):
    """RewardClipping clips the reward after the wear cost: a clip would hide the price."""
    over = ["grade=I_1", "train.episodes=2", "env.num_envs=2", "agent.compile=false", "train.progress=false",
            "logger=none", "reward=hybrid_clip", f"reward.{key}=0.03"]
    with pytest.raises(ConfigError, match=rf"^reward.{key} must be 0 with reward.clip set"):
        run_training(app_cfg("train", over), tmp_path)
    assert not any(tmp_path.iterdir())
