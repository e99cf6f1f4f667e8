"""The resume rules one by one, on hand-made inputs (no training): config/compare.py, training/resume.py.

The references are hand-written tables: which dotted keys two small configs differ on, which
rows of a CSVLogger file a resume keeps, which budgets reopen a stage.
"""

from __future__ import annotations

import pytest
import torch

from valve_torchrl.config import ConfigError
from valve_torchrl.config.compare import config_differences, flatten, ignored
from valve_torchrl.io import RunDirError
from valve_torchrl.training.resume import (
    RESUME_SAFE,
    apply_learning_rates,
    check_resume,
    continue_to_budget,
    trim_scalar_logs,
)
from valve_torchrl.training.state import TrainingState


# ------------------------------------------------------------------------- config/compare.py
def test_flatten_names_list_entries_by_index():
    cfg = {"a": {"b": 1, "c": []}, "stages": [{"grade": "I_1", "episodes": 10}, {"grade": "II"}], "xs": [1, 2]}
    assert flatten(cfg) == {"a.b": 1, "a.c": [], "stages[0].grade": "I_1", "stages[0].episodes": 10,
                            "stages[1].grade": "II", "xs": [1, 2]}


@pytest.mark.parametrize(("key", "expected"), [
    ("logger", True), ("logger.kind", True), ("loggers", False),             # a key and what is under it
    ("curriculum.stages[3].episodes", True), ("curriculum.stages[3].grade", False),
    ("train.episodes", True), ("train.episodes_x", False), ("train.progress", True),
    ("agent.lr_actor", False), ("seed", False), ("resume", True),
])
def test_ignore_patterns(key, expected):
    assert ignored(key, RESUME_SAFE) is expected


def test_config_differences_skip_safe_keys_and_defaulted_new_keys():
    stored = {"seed": 0, "logger": {"kind": "csv"}, "curriculum": {"stages": [{"grade": "I_1", "episodes": 10}]}}
    now = {"seed": 0, "logger": {"kind": "none"}, "curriculum": {"stages": [{"grade": "II", "episodes": 20}]},
           "new": {"flag": False}}
    assert config_differences(stored, now, ignore=RESUME_SAFE, defaults={"new.flag": False}) == [
        "curriculum.stages[0].grade: 'I_1' on disk, 'II' now"]
    now["new"]["flag"] = True  # a newer key away from its default is a difference
    assert config_differences(stored, now, ignore=RESUME_SAFE, defaults={"new.flag": False})[-1] == \
        "new.flag: '<absent>' on disk, True now"


# ------------------------------------------------------------------------- check_resume
def _checkpoint(episodes, config):
    return {"counters": {"episodes": episodes}, "config": config}


def test_check_resume_refuses_fewer_metric_rows_than_episodes(tmp_path):
    ckpt = tmp_path / "checkpoint.pt"
    (tmp_path / "metrics.csv").write_text("episode,return\n1,-3\n2,-2\n3,-1")  # the third row cut by a kill
    with pytest.raises(RunDirError, match=r"metrics.csv holds 2 episode rows, but .* has trained 3 episodes"):
        check_resume(_checkpoint(3, {}), ckpt, None)
    check_resume(_checkpoint(2, {}), ckpt, None)  # two whole rows: enough


def test_check_resume_names_each_key_and_the_safe_ones_pass(tmp_path):
    (tmp_path / "metrics.csv").write_text("episode\n")
    stored = {"seed": 0, "agent": {"gamma": 0.9}, "train": {"episodes": 10}}
    check_resume(_checkpoint(0, stored), tmp_path / "checkpoint.pt", {**stored, "train": {"episodes": 99}})
    with pytest.raises(ConfigError) as err:
        check_resume(_checkpoint(0, stored), tmp_path / "checkpoint.pt", {**stored, "seed": 2, "agent": {"gamma": 1}})
    assert "\n  agent.gamma: 0.9 on disk, 1 now\n  seed: 0 on disk, 2 now\n" in str(err.value)


# ------------------------------------------------------------------------- continue_to_budget
@pytest.mark.parametrize(("state", "budget", "may_extend", "trains_on"), [
    (TrainingState(episodes=20, done=True, reason="budget"), 40, True, True),     # raised: reopened
    (TrainingState(episodes=20, done=True, reason="budget"), 40, False, False),   # a later stage started
    (TrainingState(episodes=20, done=True, reason="budget"), 20, True, False),    # the same budget
    (TrainingState(episodes=20, done=True, promoted=True, reason="promoted"), 40, True, False),
    (TrainingState(episodes=5, done=True, stopped=True, reason="stop rule"), 10, True, False),  # a rule's end
    (TrainingState(episodes=5, done=True, reason="running mean return 11.0 over the last 5 episodes reached "
                   "train.keep_stop_at = 10 at episode 5"), 10, True, False),  # a checkpoint older than `stopped`
    (TrainingState(episodes=20), 30, True, True),                                  # unfinished, budget above
])
def test_continue_to_budget(state, budget, may_extend, trains_on):
    assert continue_to_budget(state, budget, "stage x", may_extend=may_extend) is trains_on
    assert state.done is (not trains_on)


def test_a_budget_at_what_an_unfinished_stage_trained_is_refused():
    with pytest.raises(ConfigError, match=r"stage x has trained 20 episodes and its budget is now 20"):
        continue_to_budget(TrainingState(episodes=20), 20, "stage x", may_extend=True)


# ------------------------------------------------------------------------- scalars and learning rates
def test_trim_scalar_logs_keeps_steps_up_to_the_checkpoint(tmp_path):
    scalars = tmp_path / "logs" / "run" / "scalars"
    scalars.mkdir(parents=True)
    (scalars / "return.csv").write_text("10,-5.0\n20,-4.0\n30,-3.0\n40,-2")  # 30 past the checkpoint, 40 cut
    (scalars / "iae.csv").write_text("10,1.0\n20,0.5\n")                     # nothing past it
    assert trim_scalar_logs(tmp_path / "logs", 20) == [scalars / "return.csv"]
    assert (scalars / "return.csv").read_text() == "10,-5.0\n20,-4.0\n"
    assert (scalars / "iae.csv").read_text() == "10,1.0\n20,0.5\n"


def test_apply_learning_rates_sets_each_group_and_names_the_changes():
    p = [torch.nn.Parameter(torch.zeros(1)), torch.nn.Parameter(torch.zeros(1))]
    optim = torch.optim.Adam([{"params": [p[0]], "lr": 1e-4}, {"params": [p[1]], "lr": 1e-3}])
    changes = apply_learning_rates(optim, [1e-4, 5e-3], "src.pt", ["agent.lr_actor", "agent.lr_critic"])
    assert changes == ["agent.lr_critic 0.001 -> 0.005"]
    assert [g["lr"] for g in optim.param_groups] == [1e-4, 5e-3]
