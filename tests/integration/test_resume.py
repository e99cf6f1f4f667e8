"""Resume and warm start: the config checked, the budget raised, the history kept, kills anywhere.

Each test trains a few rounds of 10 envs (seconds) and compares against an uninterrupted run of the
same config, which is the reference: a resumed run must equal it bit for bit (``wall_s`` aside).
Two of them are slow (``-m slow``): their rules are also tested without training, in
``tests/unit/test_resume_rules.py``, to keep the fast suite fast.
"""

from __future__ import annotations

import csv
import json
import logging
import time
from pathlib import Path

import pytest
import torch

from valve_torchrl.checkpoint import load_checkpoint
from valve_torchrl.config import ConfigError
from valve_torchrl.io import RunDirError
from valve_torchrl.train import plot_learning_curves
from valve_torchrl.training.curriculum import run_training

TINY = ["grade=I_1", "env.num_envs=10", "agent.compile=false", "train.progress=false", "train.validate_every=10",
        "train.checkpoint_every=10", "logger=csv"]
TWO = ["curriculum=graded", "curriculum.stages=[{grade:I_1,episodes:10},{grade:II,episodes:10}]",
       *[o for o in TINY if not o.startswith("grade=")]]


class Interrupt(Exception):
    pass


def kill_at(episodes: int, *, done: bool | None = None):
    """An ``on_round`` that stops the run after the round that reaches ``episodes`` (its checkpoint, if due,
    is written)."""
    def on_round(counters):
        if counters["episodes"] == episodes and (done is None or counters["done"] == done):
            raise Interrupt
    return on_round


def rows(path):
    with Path(path).open(newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def snapshot(root: Path) -> dict:
    return {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in root.rglob("*") if p.is_file()}


def same_params(a: Path, b: Path) -> None:
    pa, pb = load_checkpoint(a)["loss"], load_checkpoint(b)["loss"]
    assert pa.keys() == pb.keys()
    for k in pa:
        assert torch.equal(pa[k], pb[k]), k


def scalars(run_dir: Path) -> dict[str, str]:
    return {str(p.relative_to(run_dir)): p.read_text() for p in sorted((run_dir / "logs").rglob("*.csv"))}


# ------------------------------------------------------------------------- the config
def test_resume_refuses_another_config_naming_each_key_and_touches_nothing(app_cfg, tmp_path):
    over = [*TINY, "train.episodes=20"]
    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path, on_round=kill_at(10))
    before = snapshot(tmp_path)
    changed = ["seed=1", "agent.gamma=0.8", "reward.scale=2", "plant.k=4", "agent.lr_actor=1e-3",
               "exploration.sigma_pct=3"]
    with pytest.raises(ConfigError, match=r"was trained with another config, so resume=true refuses") as err:
        run_training(app_cfg("train", [*over, *changed, "resume=true"]), tmp_path)
    for line in ("seed: 0 on disk, 1 now", "agent.gamma: 0.9 on disk, 0.8 now", "reward.scale: 1.0 on disk, 2.0 now",
                 "plant.k: 3.8163 on disk, 4.0 now", "agent.lr_actor: 0.0001 on disk, 0.001 now",
                 "exploration.sigma_pct: 1.5 on disk, 3.0 now"):
        assert f"\n  {line}" in str(err.value), line
    assert snapshot(tmp_path) == before


@pytest.mark.slow  # fast suite: the rule's unit test (tests/unit/test_resume_rules.py)
def test_resume_may_change_the_safe_keys_and_stays_bit_identical(app_cfg, tmp_path):
    over = [*TINY, "train.episodes=30"]
    run_training(app_cfg("train", over), tmp_path / "whole")
    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path / "killed", on_round=kill_at(10))
    safe = ["train.progress=true", "agent.fast_path=false"]  # progress, and a speed switch with the same numbers
    run_training(app_cfg("train", [*over, *safe, "resume=true"]), tmp_path / "killed")
    same_params(tmp_path / "whole" / "checkpoint.pt", tmp_path / "killed" / "checkpoint.pt")
    assert rows(tmp_path / "whole" / "metrics.csv") == rows(tmp_path / "killed" / "metrics.csv")


def test_a_resume_inside_the_random_warm_up_stays_bit_identical(app_cfg, tmp_path):
    """The collector's warm-up counts every env's frames; the resume used to subtract the stored ones,
    fewer after a terminated episode, so it took random actions for longer than the whole run did."""
    over = ["grade=I_1", "env.num_envs=4", "agent.batch_size=8", "agent.compile=false", "train.progress=false",
            "logger=none", "train.episodes=16", "train.checkpoint_every=4", "train.validate_every=100",
            "reward.max_flow=150", "agent.warmup_frames=1800"]  # 3 rounds of 4 envs x 150 steps
    run_training(app_cfg("train", over), tmp_path / "whole")
    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path / "killed", on_round=kill_at(8))
    counters = load_checkpoint(tmp_path / "killed" / "checkpoint.pt")["counters"]
    assert counters["rounds"] == 2 and counters["frames"] < 2 * 4 * 150  # a termination before the kill
    run_training(app_cfg("train", [*over, "resume=true"]), tmp_path / "killed")
    assert rows(tmp_path / "whole" / "metrics.csv") == rows(tmp_path / "killed" / "metrics.csv")
    same_params(tmp_path / "whole" / "checkpoint.pt", tmp_path / "killed" / "checkpoint.pt")


# ------------------------------------------------------------------------- the budget
def test_raising_the_budget_on_resume_trains_on_to_it(app_cfg, tmp_path, caplog):
    run_training(app_cfg("train", [*TINY, "train.episodes=40"]), tmp_path / "whole")
    run_training(app_cfg("train", [*TINY, "train.episodes=20"]), tmp_path / "raised")
    with caplog.at_level(logging.INFO, logger="valve_torchrl.training.resume"):
        summary = run_training(app_cfg("train", [*TINY, "train.episodes=40", "resume=true"]), tmp_path / "raised")
    assert "the budget was raised to 40 episodes on resume; training continues from episode 20" in caplog.text
    assert summary["stages"][0]["episodes"] == 40
    same_params(tmp_path / "whole" / "checkpoint.pt", tmp_path / "raised" / "checkpoint.pt")
    assert rows(tmp_path / "whole" / "metrics.csv") == rows(tmp_path / "raised" / "metrics.csv")
    assert scalars(tmp_path / "whole") == scalars(tmp_path / "raised")  # no scalar row twice, none lost


def test_a_finished_run_resumed_again_keeps_its_record_and_policy(app_cfg, tmp_path):
    """Its ``training.json`` stays as written: its ``wall_s`` is the time that trained it, not the
    resume's few seconds (which once overwrote it: the studies' "training s" read 4 s for 15 min)."""
    run_training(app_cfg("train", TWO), tmp_path)
    kept = {name: (tmp_path / name).read_bytes() for name in ("training.json", "policy.pt")}
    stamps = {name: (tmp_path / name).stat().st_mtime_ns for name in kept}
    summary = run_training(app_cfg("train", [*TWO, "resume=true"]), tmp_path)
    assert {name: (tmp_path / name).read_bytes() for name in kept} == kept
    assert {name: (tmp_path / name).stat().st_mtime_ns for name in kept} == stamps
    assert summary == json.loads(kept["training.json"])
    # Killed between training.json and the curriculum's policy.pt: the resume publishes it, and only it
    (tmp_path / "policy.pt").unlink()
    run_training(app_cfg("train", [*TWO, "resume=true"]), tmp_path)
    assert (tmp_path / "policy.pt").read_bytes() == kept["policy.pt"]
    assert (tmp_path / "training.json").stat().st_mtime_ns == stamps["training.json"]


def test_a_raised_budget_adds_its_time_to_the_runs_wall_time(app_cfg, tmp_path):
    run_training(app_cfg("train", [*TINY, "train.episodes=20"]), tmp_path)
    record = json.loads((tmp_path / "training.json").read_text())
    first = 1e6  # the first process's time, planted: far above anything this call takes
    (tmp_path / "training.json").write_text(json.dumps({**record, "wall_s": first}))
    t0 = time.perf_counter()
    summary = run_training(app_cfg("train", [*TINY, "train.episodes=30", "resume=true"]), tmp_path)
    elapsed = time.perf_counter() - t0
    # the first process's time plus this one's (which alone is at most the call's elapsed time)
    assert first < summary["wall_s"] <= first + elapsed
    assert json.loads((tmp_path / "training.json").read_text())["wall_s"] == summary["wall_s"]
    assert summary["stage_wall_s"] == sum(st["wall_s"] for st in summary["stages"])


def test_a_budget_below_what_an_unfinished_stage_trained_is_refused(app_cfg, tmp_path):
    over = [*TINY, "train.episodes=40"]
    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path, on_round=kill_at(20))
    before = snapshot(tmp_path)
    with pytest.raises(ConfigError, match=r"has trained 20 episodes and its budget is now 20 .* give more than 20"):
        run_training(app_cfg("train", [*over, "train.episodes=20", "resume=true"]), tmp_path)
    assert snapshot(tmp_path) == before


def test_a_raised_budget_leaves_a_stage_that_a_later_stage_started_from(app_cfg, tmp_path, caplog):
    run_training(app_cfg("train", TWO), tmp_path)
    with caplog.at_level(logging.INFO, logger="valve_torchrl.training.resume"):
        summary = run_training(app_cfg("train", [*TWO, "curriculum.budget_scale=2", "resume=true"]), tmp_path)
    assert [s["episodes"] for s in summary["stages"]] == [10, 20]  # stage 2 trained on; stage 1 kept
    assert "budget is now 20 episodes, but this stage keeps its 10" in caplog.text


# ------------------------------------------------------------------------- warm start
def test_init_from_with_new_learning_rates_applies_them_and_says_so(app_cfg, tmp_path, caplog):
    run_training(app_cfg("train", [*TINY, "train.episodes=10"]), tmp_path / "a")
    src = tmp_path / "a" / "checkpoint.pt"
    assert [g["lr"] for g in load_checkpoint(src)["optim"]["param_groups"]] == [1e-4, 1e-3]
    with caplog.at_level(logging.WARNING, logger="valve_torchrl.training.resume"):
        run_training(app_cfg("train", [*TINY, "train.episodes=10", f"init_from={src}", "agent.lr_actor=0.002",
                                       "agent.lr_critic=0.02"]), tmp_path / "b")
    assert [g["lr"] for g in load_checkpoint(tmp_path / "b" / "checkpoint.pt")["optim"]["param_groups"]] == [0.002, 0.02]
    assert "with this run's learning rates (agent.lr_actor 0.0001 -> 0.002, agent.lr_critic 0.001 -> 0.02)" \
        in caplog.text


# ------------------------------------------------------------------------- the history
def test_resume_in_an_empty_directory_says_it_starts_fresh(app_cfg, tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="valve_torchrl.training.resume"):
        run_training(app_cfg("train", [*TINY, "train.episodes=10", "resume=true"]), tmp_path)
    assert f"resume=true: {tmp_path} holds no checkpoint, so training starts fresh" in caplog.text
    assert len(rows(tmp_path / "metrics.csv")) == 10


@pytest.mark.parametrize("damage", ["missing", "short"])
def test_a_resume_whose_metrics_are_lost_is_refused(damage, app_cfg, tmp_path):
    over = [*TINY, "train.episodes=30"]
    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path, on_round=kill_at(20))
    metrics = tmp_path / "metrics.csv"
    if damage == "missing":
        metrics.unlink()
    else:
        metrics.write_text("".join(metrics.read_text().splitlines(keepends=True)[:6]))  # header and 5 rows
    before = snapshot(tmp_path)
    found = "is missing" if damage == "missing" else "holds 5 episode rows"
    with pytest.raises(RunDirError, match=rf"metrics.csv {found}, but .*checkpoint.pt has trained 20 episodes"):
        run_training(app_cfg("train", [*over, "resume=true"]), tmp_path)
    assert snapshot(tmp_path) == before


@pytest.mark.slow  # fast suite: the rule's unit test (tests/unit/test_resume_rules.py)
def test_scalars_logged_after_the_checkpoint_are_not_logged_twice(app_cfg, tmp_path):
    over = [*TINY, "train.episodes=40", "train.checkpoint_every=20"]
    run_training(app_cfg("train", over), tmp_path / "whole")
    with pytest.raises(Interrupt):  # after episode 30: its rows are on disk, its checkpoint is not
        run_training(app_cfg("train", over), tmp_path / "killed", on_round=kill_at(30))
    steps = [ln.split(",")[0] for ln in (tmp_path / "killed" / "logs").rglob("return.csv").__next__().read_text().split()]
    assert steps == ["10", "20", "30"]
    run_training(app_cfg("train", [*over, "resume=true"]), tmp_path / "killed")
    assert scalars(tmp_path / "whole") == scalars(tmp_path / "killed")
    assert rows(tmp_path / "whole" / "metrics.csv") == rows(tmp_path / "killed" / "metrics.csv")


# ----------------------------------------------------------------------- kills anywhere
def test_a_kill_between_the_final_checkpoint_and_the_export_resumes(app_cfg, tmp_path):
    """Stage 1 killed after its final checkpoint (no policy.pt, no stage.json), then the run killed
    before its top-level files: each resume goes on and ends as the uninterrupted run."""
    run_training(app_cfg("train", TWO), tmp_path / "whole")
    killed = tmp_path / "killed"
    with pytest.raises(Interrupt):
        run_training(app_cfg("train", TWO), killed, on_round=kill_at(10, done=True))
    s1 = killed / "stages" / "01_I_1"
    assert (s1 / "checkpoint.pt").is_file() and not (s1 / "policy.pt").exists() and not (s1 / "stage.json").exists()

    def killed_while_drawing(*a):
        raise Interrupt

    with pytest.raises(Interrupt):  # stage 1 re-exported, stage 2 trained, then killed before the top-level files
        run_training(app_cfg("train", [*TWO, "resume=true"]), killed, plot_curves=killed_while_drawing)
    assert (s1 / "policy.pt").is_file() and not (killed / "policy.pt").exists()
    run_training(app_cfg("train", [*TWO, "resume=true"]), killed, plot_curves=plot_learning_curves)
    for stage in ("01_I_1", "02_II"):
        w, k = tmp_path / "whole" / "stages" / stage, killed / "stages" / stage
        same_params(w / "checkpoint.pt", k / "checkpoint.pt")
        sw, sk = (json.loads((d / "stage.json").read_text()) for d in (w, k))
        assert {**sw, "wall_s": None} == {**sk, "wall_s": None}, stage
        pw, pk = torch.jit.load(str(w / "policy.pt")), torch.jit.load(str(k / "policy.pt"))
        obs = torch.tensor([[30.0, 5.0, 100.0], [70.0, -3.0, -50.0]])
        assert torch.equal(pw(obs), pk(obs)), stage
    assert (killed / "policy.pt").read_bytes() == (killed / "stages" / "02_II" / "policy.pt").read_bytes()
    assert (killed / "training.json").is_file() and (killed / "learning_curves.png").is_file()
    published = (killed / "policy.pt").stat().st_mtime_ns
    run_training(app_cfg("train", [*TWO, "resume=true"]), killed)  # finished: the policy is not made to look newer
    assert (killed / "policy.pt").stat().st_mtime_ns == published
