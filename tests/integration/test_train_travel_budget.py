"""A travel budget in training (issue 15, ``training.dual``): the multiplier's rounds, resume, stages.

References: today's run without a budget (a budget that never binds keeps the multiplier at 0, so
its run must be today's bit for bit but for the budget's own columns and checkpoint entry); the
dual rule applied in the test to the travel each round logged; an uninterrupted run (a resumed one
must equal it). The stacked agents' equivalence is in ``test_agents.py``, the unit rules in
``tests/unit/test_travel_budget.py``.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from run_compare import flat, rows

from valve_torchrl.checkpoint import load_checkpoint
from valve_torchrl.training.curriculum import run_training

TINY = ["grade=I_1", "train.episodes=20", "env.num_envs=5", "agent.compile=false", "train.progress=false",
        "logger=none", "train.validate_every=10", "train.checkpoint_every=10"]
BUDGET = ["reward.travel_budget=0.3", "reward.travel_dual_lr=0.05", "reward.travel_weight=0.01"]
DUAL_COLUMNS = ("travel_weight", "travel_per_step")


class Interrupt(Exception):
    pass


def rounds(path: Path) -> list[tuple[float, float]]:
    """``(travel_weight, travel_per_step)`` of each round, in order (every row of a round shares them)."""
    seen: list[tuple[float, float]] = []
    for r in rows(path):
        pair = (float(r["travel_weight"]), float(r["travel_per_step"]))
        if not seen or seen[-1] != pair:
            seen.append(pair)
    return seen


def same_checkpoints(a: Path, b: Path, *, skip: tuple[str, ...] = ()) -> None:
    """Every leaf equal (tensors bit for bit), but the top-level entries ``skip``."""
    fa, fb = ({k: v for k, v in flat(load_checkpoint(p)).items() if k.split("/")[1] not in skip} for p in (a, b))
    assert set(fa) == set(fb)
    for key, value in fa.items():
        if isinstance(value, torch.Tensor):
            assert value.shape == fb[key].shape and torch.equal(value, fb[key]), key
        else:
            assert value == fb[key], key

def test_a_budget_that_never_binds_trains_todays_run_bit_for_bit(app_cfg, tmp_path):
    """lambda_0 = 0 and travel always under 1000 %/step: the multiplier stays 0, the price r - 0 x travel is r."""
    run_training(app_cfg("train", TINY), tmp_path / "today")
    run_training(app_cfg("train", [*TINY, "reward.travel_budget=1000"]), tmp_path / "budget")
    today, budget = rows(tmp_path / "today" / "metrics.csv"), rows(tmp_path / "budget" / "metrics.csv")
    assert "travel_weight" not in today[0]  # today's columns, byte for byte (no budget: no new column)
    assert [{k: v for k, v in r.items() if k not in DUAL_COLUMNS} for r in budget] == today
    assert {float(r["travel_weight"]) for r in budget} == {0.0}
    assert all(float(r["travel_per_step"]) > 0 for r in budget)  # the travel was counted
    same_checkpoints(tmp_path / "budget" / "checkpoint.pt", tmp_path / "today" / "checkpoint.pt", skip=("travel_dual",))
    assert "travel_dual" not in load_checkpoint(tmp_path / "today" / "checkpoint.pt")


def test_the_multiplier_steps_once_a_round_by_the_dual_rule_from_the_rounds_travel(app_cfg, tmp_path):
    run_training(app_cfg("train", [*TINY, *BUDGET]), tmp_path / "run")
    seen = rounds(tmp_path / "run" / "metrics.csv")
    assert len(seen) == 4 and seen[0][0] == 0.01  # 20 episodes of 5 envs; the first round at lambda_0
    for (w, travel), (w_next, _) in zip(seen, seen[1:], strict=False):
        assert w_next == max(0.0, w + 0.05 * (travel - 0.3))  # the rule, computed here in the same float64 steps
    w, travel = seen[-1]
    saved = load_checkpoint(tmp_path / "run" / "checkpoint.pt")["travel_dual"]
    assert saved["weight"] == max(0.0, w + 0.05 * (travel - 0.3)) and saved["last_travel"] == travel
    assert len({w for w, _ in seen}) == 4  # it moved every round
    # The price entered the reward: the same seed without a budget earns other returns from round 1
    run_training(app_cfg("train", TINY), tmp_path / "today")
    assert rows(tmp_path / "run" / "metrics.csv")[0]["return"] != rows(tmp_path / "today" / "metrics.csv")[0]["return"]


def test_a_killed_run_with_a_budget_resumes_to_the_uninterrupted_result(app_cfg, tmp_path):
    over = [*TINY, *BUDGET]
    run_training(app_cfg("train", over), tmp_path / "whole")

    def kill(counters):
        if counters["episodes"] == 10:  # after its checkpoint at 10 episodes
            raise Interrupt

    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path / "killed", on_round=kill)
    run_training(app_cfg("train", [*over, "resume=true"]), tmp_path / "killed")
    assert rows(tmp_path / "killed" / "metrics.csv") == rows(tmp_path / "whole" / "metrics.csv")
    same_checkpoints(tmp_path / "killed" / "checkpoint.pt", tmp_path / "whole" / "checkpoint.pt")
    assert (load_checkpoint(tmp_path / "killed" / "checkpoint.pt")["travel_dual"]
            == load_checkpoint(tmp_path / "whole" / "checkpoint.pt")["travel_dual"])


def test_the_multiplier_carries_into_the_next_curriculum_stage(app_cfg, tmp_path):
    over = ["curriculum=graded", "curriculum.stages=[{grade:I_1,episodes:10},{grade:II,episodes:10}]",
            *[o for o in TINY if not o.startswith(("grade=", "train.episodes"))], *BUDGET]
    run_training(app_cfg("train", over), tmp_path / "run")
    first, second = sorted((tmp_path / "run" / "stages").iterdir())
    carried = load_checkpoint(first / "checkpoint.pt")["travel_dual"]["weight"]
    assert carried != 0.01  # it moved in stage one
    assert rounds(second / "metrics.csv")[0][0] == carried  # stage two starts at stage one's price
