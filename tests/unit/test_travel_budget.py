"""A travel budget as a constraint (issue 15): ``reward.travel_budget``, ``reward.travel_dual_lr``.

References, each computed here and not by the code under test: the dual step
``lambda <- max(0, lambda + eta (travel - budget))`` worked by hand over a stubbed series of rounds;
the priced reward ``r - lambda_i travel_i`` from the env's own unpriced reward and its travel
entries; a round's mean travel per step counted by hand over a synthetic batch; the invariants of
projected dual ascent (it rises while over budget, falls to 0 and stays there while under).
"""

from __future__ import annotations

import math
import re

import pytest
import torch
from tensordict import TensorDict

from valve_torchrl.config import ConfigError, RewardConfig
from valve_torchrl.envs import WEAR_KEYS, ValveEnv
from valve_torchrl.training.curriculum import run_training
from valve_torchrl.training.dual import TravelDual, make_travel_dual
from valve_torchrl.training.plan import BATCHABLE
from valve_torchrl.training.stage import METRICS_COLUMNS, _RoundTracker, metrics_columns

TINY = ["grade=I_1", "train.episodes=2", "env.num_envs=2", "agent.compile=false", "train.progress=false",
        "logger=none"]


# ------------------------------------------------------------------------------ the dual step
def test_the_dual_step_follows_a_hand_computed_sequence_of_rounds():
    """budget 0.5 %/step, eta 0.1, lambda_0 0.02, over a stubbed series of rounds' mean travel per step."""
    dual = TravelDual(budget=0.5, lr=0.1, weight=0.02)
    travel = [1.5, 0.9, 0.1, 0.0, 0.0, 0.0, 2.0, 0.5]
    # by hand: 0.02 + 0.1 x (1.5 - 0.5) = 0.12; + 0.04 = 0.16; - 0.04 = 0.12; - 0.05 = 0.07; - 0.05 = 0.02;
    # max(0, 0.02 - 0.05) = 0; + 0.15 = 0.15; + 0 = 0.15
    expected = [0.12, 0.16, 0.12, 0.07, 0.02, 0.0, 0.15, 0.15]
    got = [dual.update(t) for t in travel]
    assert got == pytest.approx(expected, abs=1e-15)
    assert dual.weight == got[-1] and dual.last_travel == 0.5


@pytest.mark.parametrize("seed", range(5))
def test_the_multiplier_rises_while_over_budget_and_decays_to_zero_while_under(seed):
    g = torch.Generator().manual_seed(seed)
    budget, lr = 0.3, 0.01
    dual = TravelDual(budget, lr, weight=0.0)
    over = (budget + 0.05 + torch.rand(20, generator=g, dtype=torch.float64)).tolist()
    for t in over:
        before = dual.weight
        assert dual.update(t) > before  # strictly, by lr x (t - budget) > 0
    peak = dual.weight
    under = (budget * torch.rand(200, generator=g, dtype=torch.float64) * 0.9).tolist()  # at least 0.03 under
    path = [dual.update(t) for t in under]
    assert all(b <= a for a, b in zip([peak, *path], path, strict=False))  # never rises while under
    assert all(w >= 0.0 for w in path)  # projected on lambda >= 0
    first_zero = path.index(0.0)
    assert first_zero <= math.ceil(peak / (lr * 0.1 * budget))  # each step falls by >= lr x 0.1 budget
    assert all(w == 0.0 for w in path[first_zero:])  # and stays there


def test_a_checkpointed_multiplier_continues_bit_for_bit():
    a = TravelDual(0.4, 0.003, 0.01)
    for t in (1.0, 0.7, 0.2):
        a.update(t)
    b = TravelDual(0.4, 0.003, 0.01)
    b.load_state_dict(a.state_dict())
    for t in (0.9, 0.1):
        assert a.update(t) == b.update(t)
    assert make_travel_dual(RewardConfig()) is None  # no budget: no multiplier at all


# --------------------------------------------------------------------------- the priced reward
def _rollout(env: ValveEnv, steps: int = 40, seed: int = 1):
    td = env.reset()
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(steps):
        a = 0.6 * torch.rand(env.batch_size[0], 1, generator=g) - 0.8  # u in [10, 40] %, the flow in range
        td = env.step(td.set("action", a))
        out.append(td["next"].clone())
        td = td["next"].exclude("reward", "done", "terminated", "truncated", *WEAR_KEYS)
    return torch.stack(out, 1)


def test_the_reward_with_per_env_weights_is_the_plain_reward_minus_each_envs_price():
    B, weights = 3, [0.0, 0.05, 0.3]
    plain = _rollout(ValveEnv(batch_size=[B], seed=4))
    env = ValveEnv(batch_size=[B], seed=4, reward_cfg=RewardConfig(travel_budget=0.5, reversal_weight=0.2))
    env.set_travel_weight(weights)
    priced = _rollout(env)
    torch.testing.assert_close(priced["observation"], plain["observation"], rtol=0, atol=0)  # same trajectory
    lam = torch.tensor(weights)[:, None, None]
    cost = lam * priced["valve_travel"] + 0.2 * priced["valve_reversals"]
    torch.testing.assert_close(priced["reward"], plain["reward"] - cost, rtol=1e-5, atol=1e-5)
    assert bool((priced["valve_travel"].sum(1) > 10).all())  # the valve moved: the prices were charged
    torch.testing.assert_close(env.travel_weight, torch.tensor(weights, dtype=torch.float64), rtol=0, atol=0)


def test_one_weight_per_env_is_the_shared_weight_bit_for_bit():
    shared = _rollout(ValveEnv(batch_size=[3], seed=2, reward_cfg=RewardConfig(travel_weight=0.05)))
    env = ValveEnv(batch_size=[3], seed=2, reward_cfg=RewardConfig(travel_weight=0.05))
    env.set_travel_weight([0.05, 0.05, 0.05])  # Python floats: float64 (a float32 0.05 is another number)
    per_env = _rollout(env)
    assert torch.equal(shared["reward"], per_env["reward"])


def test_a_budget_counts_the_travel_even_at_a_zero_multiplier():
    """lambda_0 = 0 prices nothing: the reward is the plain env's exactly, and the travel is counted."""
    plain = _rollout(ValveEnv(batch_size=[2], seed=5))
    budget = _rollout(ValveEnv(batch_size=[2], seed=5, reward_cfg=RewardConfig(travel_budget=0.2)))
    assert torch.equal(budget["reward"], plain["reward"])
    assert all(key in budget.keys() for key in WEAR_KEYS) and not any(key in plain.keys() for key in WEAR_KEYS)


@pytest.mark.parametrize(("weight", "error", "match"), [
    (-0.1, ValueError, ">= 0"), (math.nan, ValueError, "finite"), (math.inf, ValueError, "finite"),
    ([0.1, 0.2], ValueError, "one per env"),
])
def test_set_travel_weight_refuses_a_bad_weight_and_keeps_the_old_one(weight, error, match):
    env = ValveEnv(batch_size=[3], seed=0, reward_cfg=RewardConfig(travel_weight=0.05))
    with pytest.raises(error, match=match):
        env.set_travel_weight(weight)
    assert env.travel_weight.tolist() == [0.05] * 3


def test_set_travel_weight_refuses_an_env_that_counts_no_wear():
    with pytest.raises(RuntimeError, match="counts no wear"):
        ValveEnv(batch_size=[2], seed=0).set_travel_weight(0.1)


# ------------------------------------------------------------------ the round's travel, the columns
def test_the_rounds_travel_per_step_is_the_mean_over_the_valid_frames():
    """Two envs of a round, one batch of 4 steps: env 0 ends at step 2 (steps 3, 4 are the next
    episode's), env 1 runs on; a third env is beyond the round's quota. By hand: (1 + 2 + 3 + 5 + 7 +
    11 + 13) / 7 = 6."""
    E, S = 3, 4
    travel = torch.tensor([[1.0, 2.0, 3.0, 100.0], [5.0, 7.0, 11.0, 13.0], [50.0, 50.0, 50.0, 50.0]])
    done = torch.zeros(E, S, dtype=torch.bool)
    done[0, 2] = True
    batch = TensorDict({"next": {
        "done": done[..., None], "terminated": torch.zeros(E, S, 1, dtype=torch.bool),
        "observation": torch.zeros(E, S, 3), "valve_travel": travel[..., None],
        "episode_reward": torch.zeros(E, S, 1), "step_count": torch.ones(E, S, 1, dtype=torch.int64),
    }}, batch_size=[E, S])
    tracker = _RoundTracker(E, 0.0, 1.0, travel=True)
    tracker.start(2)
    tracker.add(batch)
    assert tracker.frames == 7
    assert tracker.travel_per_step() == 6.0


def test_the_budget_columns_come_only_with_a_budget():
    assert metrics_columns(("loss_actor", "loss_value")) == METRICS_COLUMNS
    assert "travel_weight" not in METRICS_COLUMNS
    assert metrics_columns(("loss_actor", "loss_value"), True)[-2:] == ("travel_weight", "travel_per_step")
    assert {"reward.travel_budget", "reward.travel_weight", "reward.travel_dual_lr"} <= set(BATCHABLE)


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(("override", "key", "rule"), [
    ("reward.travel_budget=0", "reward.travel_budget", "> 0"),
    ("reward.travel_budget=-0.5", "reward.travel_budget", "> 0"),
    ("reward.travel_budget=nan", "reward.travel_budget", "finite"),
    ("reward.travel_budget=inf", "reward.travel_budget", "finite"),
    ("reward.travel_dual_lr=0", "reward.travel_dual_lr", "> 0"),
    ("reward.travel_dual_lr=-0.001", "reward.travel_dual_lr", "> 0"),
    ("reward.travel_dual_lr=nan", "reward.travel_dual_lr", "finite"),
    ("reward.travel_weight=-0.01 reward.travel_budget=0.5", "reward.travel_weight", ">= 0"),
    ("reward=hybrid_clip reward.travel_budget=0.5", "reward.travel_budget", "reward.clip"),
])
def test_a_bad_budget_is_refused_naming_the_key_and_nothing_is_written(override, key, rule, app_cfg, tmp_path):
    with pytest.raises(ConfigError, match=f"^{re.escape(key)} must be .*{re.escape(rule)}"):
        run_training(app_cfg("train", [*TINY, *override.split()]), tmp_path)
    assert not any(tmp_path.iterdir())
