"""Training a stage end to end at a tiny budget: artifacts, checkpoints, resume, export, loggers."""

import csv
import json
from pathlib import Path

import pytest
import torch

from valve_torchrl.checkpoint import CheckpointError, load_checkpoint
from valve_torchrl.training.curriculum import run_training

TINY = ["grade=I_1", "train.episodes=20", "env.num_envs=10", "agent.compile=false", "train.progress=false",
        "train.validate_every=10", "train.checkpoint_every=10", "logger=csv"]


class Interrupt(Exception):
    pass


def rows(path):
    with Path(path).open(newline="") as fh:
        return list(csv.DictReader(fh))


def params(ckpt_path):
    return load_checkpoint(ckpt_path)["loss"]


def test_smoke_run_writes_every_artifact(app_cfg, tmp_path):
    summary = run_training(app_cfg("train", TINY), tmp_path)
    for name in ("checkpoint.pt", "policy.pt", "metrics.csv", "stage.json", "training.json"):
        assert (tmp_path / name).is_file(), name
    table = rows(tmp_path / "metrics.csv")
    assert len(table) == 20 and [int(r["episode"]) for r in table] == list(range(1, 21))
    assert {"episode", "return", "steps", "mean_abs_error", "sigma", "loss_actor", "loss_value", "wall_s"} <= set(table[0])
    assert all(int(r["steps"]) == 150 or r["terminated"] == "True" for r in table)
    scalars = {p.stem for p in (tmp_path / "logs").rglob("*.csv")}
    assert {"return", "sigma_pct", "loss_actor", "iae"} <= scalars  # train/* and val/* via CSVLogger
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert {"loss", "optim", "exploration", "replay", "rng", "counters", "signature", "config"} <= set(ckpt)
    assert ckpt["counters"]["episodes"] == 20 and summary["stages"][0]["episodes"] == 20
    # The OU sigma decays geometrically from 1.5 % with the frames collected.
    assert float(table[-1]["sigma"]) < 1.5


def test_resume_after_a_kill_is_bit_identical(app_cfg, tmp_path):
    over = [*TINY, "train.episodes=40"]
    run_training(app_cfg("train", over), tmp_path / "whole")

    def kill(counters):
        if counters["episodes"] == 20:  # the checkpoint at 20 episodes was just written
            raise Interrupt

    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path / "killed", on_round=kill)
    assert len(rows(tmp_path / "killed" / "metrics.csv")) == 20
    run_training(app_cfg("train", [*over, "resume=true"]), tmp_path / "killed")
    a, b = params(tmp_path / "whole" / "checkpoint.pt"), params(tmp_path / "killed" / "checkpoint.pt")
    for k in a:
        assert torch.equal(a[k], b[k]), k
    ra, rb = rows(tmp_path / "whole" / "metrics.csv"), rows(tmp_path / "killed" / "metrics.csv")
    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in ra], [{k: v for k, v in r.items() if k != "wall_s"} for r in rb]
    assert strip[0] == strip[1]


def test_resume_of_a_stage_killed_before_its_first_checkpoint_starts_it_over(app_cfg, tmp_path):
    over = [*TINY, "train.checkpoint_every=100"]
    run_training(app_cfg("train", over), tmp_path / "whole")

    def kill(counters):
        raise Interrupt  # after the first round: 10 episodes logged, no checkpoint yet

    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path / "killed", on_round=kill)
    assert len(rows(tmp_path / "killed" / "metrics.csv")) == 10
    assert not (tmp_path / "killed" / "checkpoint.pt").exists()
    with pytest.raises(FileExistsError, match="refusing to overwrite"):  # without resume: refused
        run_training(app_cfg("train", over), tmp_path / "killed")
    run_training(app_cfg("train", [*over, "resume=true"]), tmp_path / "killed")
    a, b = params(tmp_path / "whole" / "checkpoint.pt"), params(tmp_path / "killed" / "checkpoint.pt")
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert [r["return"] for r in rows(tmp_path / "killed" / "metrics.csv")] == \
        [r["return"] for r in rows(tmp_path / "whole" / "metrics.csv")]


def test_resume_of_a_finished_run_changes_nothing(app_cfg, tmp_path):
    run_training(app_cfg("train", TINY), tmp_path)
    before = (tmp_path / "checkpoint.pt").read_bytes()
    run_training(app_cfg("train", [*TINY, "resume=true"]), tmp_path)
    assert (tmp_path / "checkpoint.pt").read_bytes() == before


def test_fresh_run_refuses_a_directory_with_a_checkpoint(app_cfg, tmp_path):
    run_training(app_cfg("train", TINY), tmp_path)
    before = (tmp_path / "checkpoint.pt").read_bytes()
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        run_training(app_cfg("train", TINY), tmp_path)
    assert (tmp_path / "checkpoint.pt").read_bytes() == before


def test_init_from_warm_starts_and_refuses_a_mismatched_network(app_cfg, tmp_path):
    run_training(app_cfg("train", TINY), tmp_path / "a")
    src = tmp_path / "a" / "checkpoint.pt"
    start = {}
    run_training(app_cfg("train", [*TINY, f"init_from={src}"]), tmp_path / "b",
                 on_start=lambda loss: start.update({k: v.clone() for k, v in loss.state_dict().items()}))
    for k, v in params(src).items():
        assert torch.equal(start[k], v), k
    with pytest.raises(CheckpointError, match=r"actor_hidden: checkpoint has \[3\], this run needs \[64, 64\]"):
        run_training(app_cfg("train", [*TINY, "agent=ddpg_wide", f"init_from={src}"]), tmp_path / "c")
    assert not (tmp_path / "c" / "checkpoint.pt").exists()


@pytest.mark.parametrize("damage", ["missing", "truncated", "garbage"])
def test_bad_checkpoint_is_a_clear_error_and_nothing_is_lost(damage, app_cfg, tmp_path):
    run_training(app_cfg("train", TINY), tmp_path / "a")
    src = tmp_path / "a" / "checkpoint.pt"
    good = src.read_bytes()
    bad = tmp_path / "bad.pt"
    if damage == "truncated":
        bad.write_bytes(good[: len(good) // 2])
    elif damage == "garbage":
        bad.write_bytes(b"not a checkpoint at all" * 100)
    with pytest.raises(CheckpointError, match=r"checkpoint: .*(no file|corrupt or truncated)"):
        run_training(app_cfg("train", [*TINY, f"init_from={bad}"]), tmp_path / "b")
    assert src.read_bytes() == good
    assert not (tmp_path / "b" / "checkpoint.pt").exists()


def test_wandb_offline_writes_a_run_with_the_logged_keys(app_cfg, tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    run_training(app_cfg("train", [*TINY, "logger=wandb", "train.episodes=10"]), tmp_path)
    runs = list((tmp_path / "wandb").glob("offline-run-*"))
    assert len(runs) == 1
    files = list(runs[0].glob("run-*.wandb"))
    assert files and files[0].stat().st_size > 0
    blob = files[0].read_bytes()
    for key in (b"train/return", b"train/sigma_pct", b"val/iae"):
        assert key in blob, key


def test_evaluate_runs_the_trained_policy_beside_the_pid(app_cfg, tmp_path):
    run_training(app_cfg("train", TINY), tmp_path / "train")
    from valve_torchrl.evaluation import run_evaluation

    plan = app_cfg("evaluate", ["experiment=expt1_constant", "controllers=[pid,ddpg]",
                                f"policy={tmp_path / 'train' / 'policy.pt'}", "sim.duration=100", "figures=false"])
    res = run_evaluation(plan, tmp_path / "eval")
    assert set(res) == {"pid", "ddpg"}
    assert json.loads((tmp_path / "eval" / "metrics.json").read_text())["ddpg"]["iae"] > 0


@pytest.mark.parametrize(("override", "key"), [
    ("reward.kind=quadratic", "reward.kind"),
    ("exploration.kind=pink", "exploration.kind"),
    ("logger.kind=tensorboardx", "logger.kind"),
    ("algo.name=ppo", "algo.name"),
    ("agent.actor.head=softsign", "agent.actor.head"),
    ("plant.kind=soft_foptd", "plant.kind"),
])
def test_an_unknown_option_is_refused_with_its_registry_and_nothing_written(override, key, app_cfg, tmp_path):
    from valve_torchrl.config import ConfigError

    with pytest.raises(ConfigError, match=rf"{key} must be one of \[.+\], got '"):
        run_training(app_cfg("train", [*TINY, override]), tmp_path)
    assert not any(tmp_path.iterdir())


def test_a_sampler_without_a_target_is_refused(app_cfg, tmp_path):
    from valve_torchrl.config import ConfigError

    with pytest.raises(ConfigError, match=r"agent.sampler must be a mapping with a _target_"):
        run_training(app_cfg("train", [*TINY, "~agent.sampler._target_"]), tmp_path)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("target", ["torchrl.data.NoSuchSampler", "torchrl.data.LazyTensorStorage"])
def test_a_sampler_that_is_not_a_sampler_class_is_refused(target, app_cfg, tmp_path):
    from valve_torchrl.config import ConfigError

    with pytest.raises(ConfigError, match=rf"agent.sampler._target_ must name a torchrl.data Sampler class, "
                                          rf"got '{target}'"):
        run_training(app_cfg("train", ["curriculum=graded", *TINY[1:], f"agent.sampler._target_={target}"]), tmp_path)
    assert not any(tmp_path.iterdir())


def test_another_torchrl_sampler_trains_through_the_buffer(app_cfg, tmp_path):
    """agent.sampler swaps the replay sampler (here TorchRL's SamplerWithoutReplacement): drawn per update."""
    over = [*TINY, "train.episodes=10", "agent.sampler._target_=torchrl.data.SamplerWithoutReplacement"]
    summary = run_training(app_cfg("train", over), tmp_path)
    assert summary["stages"][0]["updates"] > 0
    assert load_checkpoint(tmp_path / "checkpoint.pt")["config"]["agent"]["sampler"] == {
        "_target_": "torchrl.data.SamplerWithoutReplacement"}


def test_a_checkpoint_from_before_the_algo_and_head_keys_still_loads(app_cfg, tmp_path):
    """Checkpoints written before the signature's algo and actor_head existed imply ddpg and tanh."""
    short = [*TINY, "train.episodes=10"]
    run_training(app_cfg("train", short), tmp_path / "a")
    old = load_checkpoint(tmp_path / "a" / "checkpoint.pt")
    for key in ("algo", "actor_head"):
        del old["signature"][key]
    torch.save(old, tmp_path / "old.pt")
    run_training(app_cfg("train", [*short, f"init_from={tmp_path / 'old.pt'}"]), tmp_path / "b")
    assert (tmp_path / "b" / "policy.pt").is_file()
