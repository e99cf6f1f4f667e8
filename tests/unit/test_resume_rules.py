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


# ------------------------------------------------------------------ another plan's directory
def _snapshot(root):
    return {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in root.rglob("*") if p.is_file()}


def _graded_run(root):
    """What a finished graded run leaves: its seven stages, its policy.pt and training.json (stand-ins)."""
    for i, grade in enumerate(("I_1", "I_2", "II", "III", "IV", "V", "VI"), 1):
        d = root / "stages" / f"0{i}_{grade}"
        d.mkdir(parents=True)
        (d / "checkpoint.pt").write_bytes(b"graded stage")
    (root / "policy.pt").write_bytes(b"graded policy")
    (root / "training.json").write_text('{"curriculum": "graded"}')


@pytest.mark.parametrize(("overrides", "match"), [
    # a graded run resumed as direct trained stages/01_VI beside its stages and published over it
    (["curriculum=direct"], r"holds stages this plan does not have: \['01_I_1', '02_I_2'"),
    (["grade=I_1", "train.episodes=5"], r"holds a curriculum's stages .*this plan is one stage"),
    (["curriculum=direct", "train.agents=2"], r"holds a single run's results \(\['policy.pt', 'stages', 'training.json'\]"),
])
def test_a_resume_by_another_plan_is_refused_and_touches_nothing(app_cfg, tmp_path, overrides, match):
    from valve_torchrl.training.agents import run_agents
    from valve_torchrl.training.curriculum import run_training

    _graded_run(tmp_path)
    before = _snapshot(tmp_path)
    plan = app_cfg("train", [*overrides, "resume=true", "agent.compile=false", "train.progress=false"])
    with pytest.raises(RunDirError, match=match):
        (run_agents if plan.agents else run_training)(plan, tmp_path)
    assert _snapshot(tmp_path) == before


def test_a_stacked_run_resumed_alone_or_with_other_agents_is_refused(app_cfg, tmp_path):
    """Resumed without train.agents, a stacked run trained a single run at its top; with another N
    or seed, new agent directories beside the old ones."""
    import json

    from valve_torchrl.training.agents import run_agents
    from valve_torchrl.training.curriculum import run_training

    listing = {"n_agents": 2, "agents_matmul": "per_agent", "curriculum": "single", "axes": {},
               "agents": [{"index": 0, "dir": "0_seed:0", "seed": 0}, {"index": 1, "dir": "1_seed:1", "seed": 1}],
               "finished": False}
    (tmp_path / "agents.json").write_text(json.dumps(listing))
    for d in ("0_seed:0", "1_seed:1"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "checkpoint.pt").write_bytes(b"agent")
    before = _snapshot(tmp_path)
    common = ["grade=I_1", "train.episodes=5", "resume=true", "agent.compile=false", "train.progress=false"]
    with pytest.raises(RunDirError, match=r"holds a run of several agents \(agents.json\); resume it with its train.agents"):
        run_training(app_cfg("train", common), tmp_path)
    with pytest.raises(RunDirError, match=r"n_agents: 2 on disk, 3 now"):
        run_agents(app_cfg("train", [*common, "train.agents=3"]), tmp_path)
    with pytest.raises(RunDirError, match=r"agents: .*'seed': 0.* on disk, .*'seed': 5.* now"):
        run_agents(app_cfg("train", [*common, "train.agents=2", "seed=5"]), tmp_path)
    assert _snapshot(tmp_path) == before
