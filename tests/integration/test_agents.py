"""``train.agents=N``: N agents in one process, each bit for bit the separate run of its seed.

The reference is the separate run itself (``run_training`` with ``train.agents=1`` at that seed,
or at that axis value): its ``metrics.csv`` rows (but the wall clock) and every tensor of its
checkpoints must come out of the batched run unchanged.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from run_compare import flat, rows

from valve_torchrl.checkpoint import load_checkpoint
from valve_torchrl.config import ConfigError
from valve_torchrl.controllers.policy import load_policy
from valve_torchrl.reporting.results import find_jobs, find_training_runs
from valve_torchrl.training.agents import AgentStreams, run_agents
from valve_torchrl.training.curriculum import run_training as run_one


def run_training(plan, out_dir, **kwargs):
    """What the train app runs: one agent's run, or the agents of one (``train.py``)."""
    return (run_agents if plan.agents else run_one)(plan, out_dir, **kwargs)

TINY = ["grade=I_1", "train.episodes=10", "env.num_envs=5", "agent.compile=false", "train.progress=false",
        "logger=none", "train.validate_every=5", "train.checkpoint_every=5"]
REPO = Path(__file__).resolve().parents[2]


class Interrupt(Exception):
    pass


def assert_same_run(batched: Path, separate: Path):
    assert rows(batched / "metrics.csv") == rows(separate / "metrics.csv")
    a, b = flat(load_checkpoint(batched / "checkpoint.pt")), flat(load_checkpoint(separate / "checkpoint.pt"))
    assert set(a) == set(b)
    for key, value in a.items():
        if isinstance(value, torch.Tensor):
            assert value.shape == b[key].shape and torch.equal(value, b[key]), key
        else:
            assert value == b[key], key


def assert_kill_and_resume_is_uninterrupted(app_cfg, tmp_path, over):
    """Kill a run of 2 agents once both reach 5 episodes, resume it: each agent equals the uninterrupted run."""
    run_training(app_cfg("train", over), tmp_path / "whole")

    def kill(counters):
        if all(c["episodes"] == 5 for c in counters):
            raise Interrupt

    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path / "killed", on_round=kill)
    run_training(app_cfg("train", [*over, "resume=true"]), tmp_path / "killed")
    for d in ("0_seed:0", "1_seed:1"):
        assert_same_run(tmp_path / "killed" / d, tmp_path / "whole" / d)


def test_four_agents_are_their_four_separate_runs(app_cfg, tmp_path):
    summary = run_training(app_cfg("train", [*TINY, "train.agents=4", "seed=3"]), tmp_path / "batched")
    listing = json.loads((tmp_path / "batched" / "agents.json").read_text())
    assert listing["finished"] and [a["seed"] for a in listing["agents"]] == [3, 4, 5, 6]
    assert not (tmp_path / "batched" / "training.json").exists()  # a seeds study finds 4 runs, not 5
    for i, seed in enumerate((3, 4, 5, 6)):
        run_training(app_cfg("train", [*TINY, f"seed={seed}"]), tmp_path / f"single{seed}")
        agent_dir = tmp_path / "batched" / f"{i}_seed:{seed}"
        assert_same_run(agent_dir, tmp_path / f"single{seed}")
        doc = json.loads((agent_dir / "training.json").read_text())
        assert doc["seed"] == seed and summary["agents"][i]["seed"] == seed
        # The exported policy holds this agent's actor alone, as its separate run's does
        assert (agent_dir / "policy.pt").stat().st_size == (tmp_path / f"single{seed}" / "policy.pt").stat().st_size
    assert [r.seed for r in find_training_runs(tmp_path / "batched")] == [3, 4, 5, 6]


def test_agents_with_wear_weights_are_their_separate_runs(app_cfg, tmp_path):
    """The wear costs (issue 15) live in the env, per env: each agent's share is its separate run's."""
    wear = ["reward.travel_weight=0.05", "reward.reversal_weight=0.5"]
    run_training(app_cfg("train", [*TINY, *wear, "train.agents=2"]), tmp_path / "batched")
    run_training(app_cfg("train", [*TINY, *wear, "seed=1"]), tmp_path / "single")
    assert_same_run(tmp_path / "batched" / "1_seed:1", tmp_path / "single")
    plain = rows(tmp_path / "batched" / "1_seed:1" / "metrics.csv")
    run_training(app_cfg("train", [*TINY, "seed=1"]), tmp_path / "unworn")
    assert plain[0]["return"] != rows(tmp_path / "unworn" / "metrics.csv")[0]["return"]  # the wear was charged


def test_agents_under_a_travel_budget_are_their_separate_runs(app_cfg, tmp_path):
    """Each agent's multiplier steps from its own envs' travel only (training.dual): its rows, the
    budget's columns included, and its checkpoint (the multiplier too) are its separate run's."""
    budget = ["reward.travel_budget=0.3", "reward.travel_dual_lr=0.05", "reward.travel_weight=0.01"]
    run_training(app_cfg("train", [*TINY, *budget, "train.agents=2"]), tmp_path / "batched")
    for seed in (0, 1):
        run_training(app_cfg("train", [*TINY, *budget, f"seed={seed}"]), tmp_path / f"single{seed}")
        assert_same_run(tmp_path / "batched" / f"{seed}_seed:{seed}", tmp_path / f"single{seed}")
    weights = [{r["travel_weight"] for r in rows(tmp_path / f"single{seed}" / "metrics.csv")} for seed in (0, 1)]
    assert len(weights[0]) == 2 and weights[0] != weights[1]  # two rounds, two prices; each agent its own


@pytest.mark.parametrize(("axis", "value", "base"), [
    ("reward.travel_budget", "1.5", ["reward.travel_dual_lr=0.05", "reward.travel_weight=0.01"]),
    # no budget: a fixed price per agent, agent 0's 0 is no wear at all (slow: the per-env price is
    # also tested in tests/unit/test_travel_budget.py, a shared one in the wear-weights test above)
    pytest.param("reward.travel_weight", "0.05", [], marks=pytest.mark.slow),
])
def test_a_budget_or_weight_axis_value_is_the_separate_run_at_that_value(axis, value, base, app_cfg, tmp_path):
    low = "0.2" if axis == "reward.travel_budget" else "0"
    run_training(app_cfg("train", [*TINY, *base, f"++train.axes={{{axis}:[{low},{value}]}}"]), tmp_path / "batched")
    for i, v in enumerate((low, value)):
        run_training(app_cfg("train", [*TINY, *base, f"{axis}={v}"]), tmp_path / f"single{i}")
        assert_same_run(tmp_path / "batched" / f"{i}_{axis}:{float(v)!r}+seed:0", tmp_path / f"single{i}")
    a, b = (rows(tmp_path / f"single{i}" / "metrics.csv") for i in (0, 1))
    assert a[-1]["return"] != b[-1]["return"]  # the value entered the computation


@pytest.mark.slow  # the multiplier's checkpoint: test_train_travel_budget.py; a stack's resume: the test below
def test_a_killed_run_of_agents_under_a_budget_resumes_to_the_uninterrupted_result(app_cfg, tmp_path):
    assert_kill_and_resume_is_uninterrupted(
        app_cfg, tmp_path, [*TINY, "reward.travel_budget=0.3", "reward.travel_dual_lr=0.05", "train.agents=2"])


#: The env-side switches (issue 15's observation kinds and action maps, issue 14's readings): each
#: lives in the env, in each agent's own modules or in every agent's shapes alike, so agent 1 of a
#: stack must be its separate run, bit for bit. One switch per case; the reading options carry
#: their training keys (reading/train/<option>.yaml), TINY's env.num_envs=5 winning over theirs.
ENV_SWITCHES = [
    pytest.param(["obs=history"], id="obs=history"),
    pytest.param(["action=residual_pi"], id="action=residual_pi"),
    pytest.param(["obs=prev_command"], id="obs=prev_command", marks=pytest.mark.slow),
    pytest.param(["obs=valve_position"], id="obs=valve_position", marks=pytest.mark.slow),
    pytest.param(["action=incremental"], id="action=incremental", marks=pytest.mark.slow),
    pytest.param(["reading=author_head"], id="reading=author_head", marks=pytest.mark.slow),
    # The author's valve under the linear head and identity map: commands past the travel reach it
    pytest.param(["reading=author_valve", "agent.actor.head=linear", "env.command_map=identity"],
                 id="reading=author_valve", marks=pytest.mark.slow),
    pytest.param(["reading=author_reset"], id="reading=author_reset", marks=pytest.mark.slow),
    pytest.param(["reading=author_stop"], id="reading=author_stop", marks=pytest.mark.slow),
    pytest.param(["reading=author_obs_norm"], id="reading=author_obs_norm", marks=pytest.mark.slow),
    pytest.param(["reading=author_exploration"], id="reading=author_exploration", marks=pytest.mark.slow),
    # The author's schedule: one env, one update after every step (150 updates an episode)
    pytest.param(["reading=author_schedule", "env.num_envs=1", "train.episodes=2", "train.validate_every=1",
                  "train.checkpoint_every=1"], id="reading=author_schedule", marks=pytest.mark.slow),
    pytest.param(["reading=author_code", "env.num_envs=1", "train.episodes=2", "train.validate_every=1",
                  "train.checkpoint_every=1"], id="reading=author_code", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("switch", ENV_SWITCHES)
def test_an_env_side_switch_trains_each_agent_as_its_separate_run(switch, app_cfg, tmp_path):
    run_training(app_cfg("train", [*TINY, *switch, "train.agents=2"]), tmp_path / "batched")
    run_training(app_cfg("train", [*TINY, *switch, "seed=1"]), tmp_path / "single")
    assert_same_run(tmp_path / "batched" / "1_seed:1", tmp_path / "single")
    # The switch entered the computation: without it (the paper's option) the run differs
    run_training(app_cfg("train", [*TINY, *switch[1:], "seed=1"]), tmp_path / "default")
    assert rows(tmp_path / "single" / "metrics.csv") != rows(tmp_path / "default" / "metrics.csv")


def test_the_author_code_reading_keeps_and_stops_each_agent_on_its_own(app_cfg, tmp_path):
    """reading=author_code_rounds (every item but the schedule), train.keep=first_above with
    thresholds between the two agents' running means (measured): agent 1 reaches keep_at at its
    first episode and keep_stop_at in its first round, agent 0 reaches keep_at at episode 6 and
    never keep_stop_at; each is its separate run (rows, checkpoints with the kept actor,
    stage.json, policy.pt)."""
    over = [*TINY, "reading=author_code_rounds", "train.keep_at=4.5", "train.keep_stop_at=10"]
    summary = run_training(app_cfg("train", [*over, "train.agents=2"]), tmp_path / "batched")
    assert [a["stages"][0]["episodes"] for a in summary["agents"]] == [10, 5]
    assert [a["stages"][0]["kept_episode"] for a in summary["agents"]] == [6, 1]
    for seed in (0, 1):
        run_training(app_cfg("train", [*over, f"seed={seed}"]), tmp_path / f"single{seed}")
        mine, theirs = tmp_path / "batched" / f"{seed}_seed:{seed}", tmp_path / f"single{seed}"
        assert_same_run(mine, theirs)
        strip = lambda p: {k: v for k, v in json.loads(p.read_text()).items() if k != "wall_s"}  # noqa: E731
        assert strip(mine / "stage.json") == strip(theirs / "stage.json")
        obs = torch.tensor([[50.0, 20.0, 400.0], [90.0, -30.0, -900.0]])
        with torch.no_grad():  # the kept actor, alone in the file, as the separate run exports it
            assert torch.equal(load_policy(mine / "policy.pt")(obs), load_policy(theirs / "policy.pt")(obs))
        assert (mine / "policy.pt").stat().st_size == (theirs / "policy.pt").stat().st_size


@pytest.mark.slow  # compiling the stacked and the single update: about 30 s
def test_compiled_agents_are_their_compiled_separate_runs(app_cfg, tmp_path):
    """agent.compile=true (the default): the stacked fast path's steps against the separate run's."""
    over = [o for o in TINY if o != "agent.compile=false"]
    run_training(app_cfg("train", [*over, "agent.compile=true", "train.agents=2"]), tmp_path / "batched")
    run_training(app_cfg("train", [*over, "agent.compile=true", "seed=1"]), tmp_path / "single")
    assert_same_run(tmp_path / "batched" / "1_seed:1", tmp_path / "single")


def test_agents_with_caps_terms_are_their_separate_runs(app_cfg, tmp_path):
    """Both CAPS terms in the stacked actor loss (eager), the spatial draws from each agent's stream."""
    caps = ["agent.caps.lambda_t=0.5", "agent.caps.lambda_s=0.5", "agent.caps.sigma_s=0.04"]
    run_training(app_cfg("train", [*TINY, *caps, "train.agents=2"]), tmp_path / "batched")
    run_training(app_cfg("train", [*TINY, *caps, "seed=1"]), tmp_path / "single")
    assert_same_run(tmp_path / "batched" / "1_seed:1", tmp_path / "single")
    last = rows(tmp_path / "single" / "metrics.csv")[-1]  # the terms entered the loss
    assert float(last["loss_caps_temporal"]) > 0 and float(last["loss_caps_spatial"]) > 0


def test_td3_agents_are_their_separate_runs(app_cfg, tmp_path):
    """algo=td3 (eager): two critics, the smoothing noise from each agent's stream, the delayed
    actor; both agents equal their separate runs (every metrics.csv row, every checkpoint tensor)."""
    over = [*TINY, "algo=td3"]
    run_training(app_cfg("train", [*over, "train.agents=2", "seed=4"]), tmp_path / "batched")
    for i, seed in enumerate((4, 5)):
        run_training(app_cfg("train", [*over, f"seed={seed}"]), tmp_path / f"single{seed}")
        assert_same_run(tmp_path / "batched" / f"{i}_seed:{seed}", tmp_path / f"single{seed}")
    last = rows(tmp_path / "single5" / "metrics.csv")[-1]  # TD3's losses, both phases ran
    assert {"loss_actor", "loss_qvalue"} <= set(last) and float(last["loss_qvalue"]) > 0


def test_td3_agents_with_caps_terms_are_their_separate_runs(app_cfg, tmp_path):
    """CAPS in TD3's delayed actor phase (eager): the spatial draws after the smoothing noise, each
    from the agent's own stream, only on its actor updates."""
    caps = ["algo=td3", "agent.caps.lambda_t=0.5", "agent.caps.lambda_s=0.5", "agent.caps.sigma_s=0.04"]
    run_training(app_cfg("train", [*TINY, *caps, "train.agents=2"]), tmp_path / "batched")
    run_training(app_cfg("train", [*TINY, *caps, "seed=1"]), tmp_path / "single")
    assert_same_run(tmp_path / "batched" / "1_seed:1", tmp_path / "single")
    last = rows(tmp_path / "single" / "metrics.csv")[-1]
    assert float(last["loss_caps_temporal"]) > 0 and float(last["loss_caps_spatial"]) > 0


def test_sac_agents_are_their_separate_runs(app_cfg, tmp_path):
    """algo=sac (eager): each agent's temperature, its two reparameterisation draws per update and
    its collection samples from its own stream; both agents equal their separate runs."""
    over = [*TINY, "algo=sac"]
    run_training(app_cfg("train", [*over, "train.agents=2", "seed=2"]), tmp_path / "batched")
    for i, seed in enumerate((2, 3)):
        run_training(app_cfg("train", [*over, f"seed={seed}"]), tmp_path / f"single{seed}")
        assert_same_run(tmp_path / "batched" / f"{i}_seed:{seed}", tmp_path / f"single{seed}")
        obs = torch.tensor([[50.0, 20.0, 400.0], [90.0, -30.0, -900.0]])
        with torch.no_grad():  # the deterministic export, this agent's actor alone
            mine = load_policy(tmp_path / "batched" / f"{i}_seed:{seed}" / "policy.pt")(obs)
            assert torch.equal(mine, load_policy(tmp_path / f"single{seed}" / "policy.pt")(obs))
    last = rows(tmp_path / "single3" / "metrics.csv")[-1]
    assert float(last["loss_alpha"]) != 0.0


@pytest.mark.slow  # compiling the stacked and the single TD3 phases: about 40 s
def test_compiled_td3_agents_are_their_compiled_separate_runs(app_cfg, tmp_path):
    over = [o for o in TINY if o != "agent.compile=false"]
    run_training(app_cfg("train", [*over, "algo=td3", "agent.compile=true", "train.agents=2"]), tmp_path / "batched")
    run_training(app_cfg("train", [*over, "algo=td3", "agent.compile=true", "seed=1"]), tmp_path / "single")
    assert_same_run(tmp_path / "batched" / "1_seed:1", tmp_path / "single")


def test_a_killed_td3_run_resumes_every_agent_to_the_uninterrupted_result(app_cfg, tmp_path):
    """The actor delay keeps each agent's rhythm across a resume (its update count, checkpointed)."""
    assert_kill_and_resume_is_uninterrupted(app_cfg, tmp_path, [*TINY, "algo=td3", "algo.policy_delay=3", "train.agents=2"])


def test_an_axis_value_is_the_separate_run_at_that_value(app_cfg, tmp_path):
    run_training(app_cfg("train", [*TINY, "++train.axes={reward.scale:[1,30]}"]), tmp_path / "batched")  # ints: floats
    run_training(app_cfg("train", [*TINY, "reward.scale=30.0"]), tmp_path / "single")
    assert_same_run(tmp_path / "batched" / "1_reward.scale:30.0+seed:0", tmp_path / "single")
    a, b = (rows(tmp_path / "batched" / d / "metrics.csv") for d in ("0_reward.scale:1.0+seed:0",
                                                                     "1_reward.scale:30.0+seed:0"))
    assert a[0]["return"] != b[0]["return"]  # the scale entered the computation


def test_a_killed_run_resumes_every_agent_to_the_uninterrupted_result(app_cfg, tmp_path):
    over = [*TINY, "train.agents=2"]
    run_training(app_cfg("train", over), tmp_path / "whole")

    def kill(counters):
        if all(c["episodes"] == 5 for c in counters):  # every agent's checkpoint at 5 episodes is written
            raise Interrupt

    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path / "killed", on_round=kill)
    assert not json.loads((tmp_path / "killed" / "agents.json").read_text())["finished"]
    with pytest.raises(FileExistsError, match="refusing to overwrite"):  # without resume: refused
        run_training(app_cfg("train", over), tmp_path / "killed")
    run_training(app_cfg("train", [*over, "resume=true"]), tmp_path / "killed")
    for d in ("0_seed:0", "1_seed:1"):
        assert_same_run(tmp_path / "killed" / d, tmp_path / "whole" / d)
    # Resumed again once finished, nothing is rewritten: the listing (its wall time) and each record
    records = sorted((tmp_path / "killed").glob("*/training.json")) + [tmp_path / "killed" / "agents.json"]
    assert len(records) == 3
    kept = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in records}
    run_training(app_cfg("train", [*over, "resume=true"]), tmp_path / "killed")
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in records} == kept
    # Killed between the agents' records and the listing: the resume writes the listing, with the
    # records' time (the stack's clock), not its own few seconds
    listing = tmp_path / "killed" / "agents.json"
    listing.write_text(json.dumps({**json.loads(listing.read_text()), "finished": False, "wall_s": None}))
    run_training(app_cfg("train", [*over, "resume=true"]), tmp_path / "killed")
    walls = [json.loads(p.read_text())["wall_s"] for p in records[:2]]
    assert json.loads(listing.read_text()) == {**json.loads(kept[listing][0]), "wall_s": max(walls)}
    assert {p: kept[p] for p in records[:2]} == {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in records[:2]}
    # A single-agent resume of one agent's directory reads it as its own run: finished, unchanged
    before = (tmp_path / "killed" / "1_seed:1" / "metrics.csv").read_bytes()
    run_training(app_cfg("train", [*TINY, "seed=1", "resume=true"]), tmp_path / "killed" / "1_seed:1")
    assert (tmp_path / "killed" / "1_seed:1" / "metrics.csv").read_bytes() == before


@pytest.mark.slow
def test_agents_in_a_curriculum_promote_on_their_own(app_cfg, tmp_path):
    """Two stages, a promotion rule loose enough that some agents leave stage one early: each
    agent still equals its separate run, stage by stage (rows, checkpoints, stage.json)."""
    over = ["curriculum=graded", "curriculum.stages=[{grade:I_1,episodes:30,promote_at:20},{grade:II,episodes:10}]",
            "curriculum.promote_window=5", "env.num_envs=5", "agent.compile=false", "train.progress=false",
            "logger=none"]
    summary = run_training(app_cfg("train", [*over, "train.agents=3"]), tmp_path / "batched")
    first = [agent["stages"][0]["episodes"] for agent in summary["agents"]]
    assert first == [30, 10, 30]  # agent 1 reaches promote_at after 10 episodes (measured), the others never
    for seed in range(3):
        run_training(app_cfg("train", [*over, f"seed={seed}"]), tmp_path / f"single{seed}")
        for stage in sorted((tmp_path / f"single{seed}" / "stages").iterdir()):
            mine = tmp_path / "batched" / f"{seed}_seed:{seed}" / "stages" / stage.name
            assert_same_run(mine, stage)
            strip = lambda p: {k: v for k, v in json.loads(p.read_text()).items() if k != "wall_s"}  # noqa: E731
            assert strip(mine / "stage.json") == strip(stage / "stage.json")


@pytest.mark.parametrize(("override", "key"), [
    ("++train.axes={agent.batch_size:[32,64]}", "agent.batch_size"),
    ("train.agents=0", "train.agents"),
    ("train.agents_matmul=fast", "train.agents_matmul"),
    ("agent.warmup_frames=100", "agent.warmup_frames"),
    ("++train.axes={reward.travel_dual_lr:[0.001,0.01]}", "reward.travel_dual_lr"),  # no budget: no multiplier
    ("agent.sampler._target_=torchrl.data.PrioritizedSampler", "agent.sampler"),  # refused by its class, unbuilt
])
def test_a_bad_request_is_refused_naming_the_key_and_nothing_written(override, key, app_cfg, tmp_path):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        run_training(app_cfg("train", [*TINY, "train.agents=2", override]), tmp_path / "run")
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())


@pytest.mark.parametrize(("override", "key"), [
    ("algo=sac agent.compile=true", "agent.compile"),
    ("agent.caps.lambda_t=0.5 agent.compile=true", "agent.caps"),
    ("algo=td3 agent.caps.lambda_t=0.5 agent.compile=true", "agent.caps"),
])
def test_what_the_stack_does_not_do_yet_is_refused_naming_the_key(override, key, app_cfg, tmp_path):
    """What the stacked update does not run yet: refused under train.agents > 1 (no half support),
    before anything is written; one agent trains them."""
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        run_training(app_cfg("train", [*TINY, "train.agents=2", *override.split()]), tmp_path / "run")
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())


@pytest.mark.slow  # two app processes: about 30 s
def test_the_train_app_writes_each_agent_a_job_directory(tmp_path):
    """Through the app: each agent's ``.hydra/`` is its separate run's (its seed, its axis value,
    no train.agents), so the sweep aggregate reads the run directory as the multirun it stands for."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "valve_torchrl.train", *TINY, "++train.axes={reward.scale:[1.0,30.0]}",
           f"hydra.run.dir={out}"]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    names = sorted(p.name for p in out.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert names == ["0_reward.scale:1.0+seed:0", "1_reward.scale:30.0+seed:0"]
    config = yaml.safe_load((out / names[1] / ".hydra" / "config.yaml").read_text())
    assert config["reward"]["scale"] == 30.0 and config["seed"] == 0
    assert config["train"]["agents"] == 1 and config["train"]["axes"] == {}
    jobs = find_jobs(out)
    assert [j.num for j in jobs] == [0, 1] and all(j.status == "ok" for j in jobs)
    assert jobs[1].overrides["reward.scale"] == "30.0" and "train.axes" not in jobs[1].overrides
    # A re-run without resume is refused, and leaves everything as it was
    def files():  # but the app's log, which records the refusal
        return {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != "train.log"}

    before = files()
    again = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert again.returncode != 0 and "refusing to overwrite" in again.stderr
    assert files() == before


@pytest.mark.skipif(torch.cuda.is_available(), reason="auto is CUDA on this machine")
@pytest.mark.parametrize("agents", [1, 2])
def test_the_auto_device_trains_as_the_cpu_without_cuda(agents, app_cfg, tmp_path):
    """env.device=auto (CUDA when present) resolves to the CPU here: the rows of env.device=cpu."""
    for dev in ("cpu", "auto"):
        run_training(app_cfg("train", [*TINY, f"train.agents={agents}", f"env.device={dev}", f"sim.device={dev}"]),
                     tmp_path / dev)
    found = sorted(p.relative_to(tmp_path / "cpu") for p in (tmp_path / "cpu").rglob("metrics.csv"))
    assert len(found) == agents
    for rel in found:
        strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in rows(tmp_path / "cpu" / rel)]
        assert strip == [{k: v for k, v in r.items() if k != "wall_s"} for r in rows(tmp_path / "auto" / rel)]


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac"])
def test_agents_train_on_cuda(algo, app_cfg, tmp_path):
    summary = run_training(app_cfg("train", [*TINY, "train.agents=2", "env.device=cuda", "sim.device=cuda",
                                             f"algo={algo}"]), tmp_path)  # TINY: eager (SAC stacks eager only)
    assert len(summary["agents"]) == 2
    assert all(len(rows(tmp_path / d / "metrics.csv")) == 10 for d in ("0_seed:0", "1_seed:1"))


def test_an_agents_streams_on_the_cpu_are_its_separate_runs_one_global_stream():
    torch.manual_seed(7)
    expected = torch.rand(3)  # what the separate run's global RNG draws next, from the state after seeding
    torch.manual_seed(7)
    streams = AgentStreams.after_build(7, torch.device("cpu"))
    assert streams.draws is streams.replay and set(streams.state()) == {"torch"}  # a checkpoint as before
    state = streams.state()
    assert torch.equal(torch.rand(3, generator=streams.replay), expected)
    streams.load_state(state)
    assert torch.equal(torch.rand(3, generator=streams.draws), expected)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_an_agents_streams_on_cuda_draw_replay_on_the_cpu_and_the_rest_on_the_device():
    torch.manual_seed(7)
    streams = AgentStreams.after_build(7, torch.device("cuda"))
    assert streams.replay.device.type == "cpu" and streams.draws.device.type == "cuda"
    torch.manual_seed(7)  # the separate run's global RNGs, as seeded: the CPU's and the device's
    assert torch.equal(torch.rand(3, generator=streams.replay), torch.rand(3))
    assert torch.equal(torch.rand(3, generator=streams.draws, device="cuda"), torch.rand(3, device="cuda"))
    state = streams.state()
    assert set(state) == {"torch", "torch_device"}
    replay_next = torch.rand(3, generator=streams.replay)
    draws_next = torch.rand(3, generator=streams.draws, device="cuda")
    streams.load_state(state)
    assert torch.equal(torch.rand(3, generator=streams.replay), replay_next)
    assert torch.equal(torch.rand(3, generator=streams.draws, device="cuda"), draws_next)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_a_killed_run_of_agents_on_cuda_resumes_to_the_uninterrupted_result(app_cfg, tmp_path):
    """Replay on the CPU (the checkpoint's ``torch``), the networks' draws on the device (its
    ``torch_device``): both restored, so the resumed run is the uninterrupted one."""
    over = [*TINY, "train.agents=2", "env.device=cuda", "sim.device=cuda"]
    assert_kill_and_resume_is_uninterrupted(app_cfg, tmp_path, over)
    rng = load_checkpoint(tmp_path / "killed" / "0_seed:0" / "checkpoint.pt")["rng"]
    assert set(rng) == {"torch", "torch_device", "env"}
    policy = load_policy(tmp_path / "killed" / "0_seed:0" / "policy.pt")  # policy.pt is the CPU's
    assert all(t.device.type == "cpu" for t in policy.parameters())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_agents_under_a_travel_budget_train_on_cuda(app_cfg, tmp_path):
    """The per-env travel price and each agent's multiplier live on the env's device."""
    over = [*TINY, "train.agents=2", "env.device=cuda", "sim.device=cuda", "reward.travel_budget=0.3",
            "reward.travel_dual_lr=0.05", "++train.axes={reward.travel_weight:[0,0.01]}"]
    run_training(app_cfg("train", over), tmp_path)
    for d in ("0_reward.travel_weight:0.0+seed:0", "1_reward.travel_weight:0.01+seed:0"):
        assert len({r["travel_weight"] for r in rows(tmp_path / d / "metrics.csv")}) == 2


def test_the_single_run_entry_refuses_a_plan_of_several_agents(app_cfg, tmp_path):
    with pytest.raises(ValueError, match="run_agents"):
        run_one(app_cfg("train", [*TINY, "train.agents=2"]), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_a_stage_stopped_by_the_keep_rule_stays_finished_on_resume(app_cfg, tmp_path):
    """A resume of a finished run does not reopen a stage that train.keep_stop_at ended early (agent
    1 stops at episode 5 of 10, as measured above): stacked and alone, nothing is trained or rewritten."""
    over = [*TINY, "reading=author_code_rounds", "train.keep_at=4.5", "train.keep_stop_at=10"]
    for name, extra in (("batched", ["train.agents=2"]), ("single", ["seed=1"])):
        run_training(app_cfg("train", [*over, *extra]), tmp_path / name)
        files = [p for p in (tmp_path / name).rglob("*") if p.is_file()]
        stamps = {p: p.stat().st_mtime_ns for p in files}
        summary = run_training(app_cfg("train", [*over, *extra, "resume=true"]), tmp_path / name)
        stages = [a["stages"][0] for a in summary["agents"]] if extra[0].startswith("train.agents") \
            else summary["stages"]
        assert stages[-1]["episodes"] == 5
        assert {p: p.stat().st_mtime_ns for p in files if p.name != "training.json"} == \
            {p: t for p, t in stamps.items() if p.name != "training.json"}


def test_a_raised_budget_after_a_short_last_round_trains_every_agent_on(app_cfg, tmp_path):
    """7 episodes in rounds of 5 end on a round of 2; raised to 14, each agent needs two more rounds
    (5 and 2), and the stack's collector serves them: each agent is its separate run raised the same way."""
    over = [*TINY, "train.episodes=7"]
    run_training(app_cfg("train", [*over, "train.agents=2"]), tmp_path / "batched")
    raised = [*TINY, "train.episodes=14", "resume=true"]
    summary = run_training(app_cfg("train", [*raised, "train.agents=2"]), tmp_path / "batched")
    assert [a["stages"][0]["episodes"] for a in summary["agents"]] == [14, 14]
    for seed in (0, 1):
        run_training(app_cfg("train", [*over, f"seed={seed}"]), tmp_path / f"single{seed}")
        run_training(app_cfg("train", [*raised, f"seed={seed}"]), tmp_path / f"single{seed}")
        assert_same_run(tmp_path / "batched" / f"{seed}_seed:{seed}", tmp_path / f"single{seed}")


def test_each_agent_logs_to_a_wandb_run_of_its_own(app_cfg, tmp_path, monkeypatch):
    """logger=wandb with 2 agents: an offline run in each agent's directory, with its own returns
    (wandb's default in a script would hand agent 1 agent 0's run)."""
    monkeypatch.setenv("WANDB_MODE", "offline")
    run_training(app_cfg("train", [*TINY, "logger=wandb", "train.agents=2"]), tmp_path)
    for d in ("0_seed:0", "1_seed:1"):
        runs = list((tmp_path / d / "wandb").glob("offline-run-*"))
        assert len(runs) == 1, d
        (blob,) = [f.read_bytes() for f in runs[0].glob("run-*.wandb")]
        assert b"train/return" in blob and f"I_1_s{d[-1]}".encode() in blob


def test_a_refused_resume_touches_no_agents_directory(app_cfg, tmp_path):
    """Agent 0 killed before its first checkpoint (its checkpoint removed), agent 1 with one: a resume
    with another gamma is refused by agent 1's check before agent 0's unsaved rows are discarded."""
    over = [*TINY, "train.agents=2"]

    def kill(counters):
        if all(c["episodes"] == 5 for c in counters):
            raise Interrupt

    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path, on_round=kill)
    (tmp_path / "0_seed:0" / "checkpoint.pt").unlink()
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    with pytest.raises(ConfigError, match="agent.gamma"):
        run_training(app_cfg("train", [*over, "agent.gamma=0.5", "resume=true"]), tmp_path)
    assert (tmp_path / "0_seed:0" / "metrics.csv") in before
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before


def test_an_agent_finished_before_a_kill_is_left_as_it_is_by_the_resume(app_cfg, tmp_path):
    """Agent 1 stops at episode 5 (train.keep_stop_at, as above), the run is killed there, and the
    resume trains agent 0 on to 10: agent 1's files are not rewritten, and both are the whole run."""
    over = [*TINY, "reading=author_code_rounds", "train.keep_at=4.5", "train.keep_stop_at=10", "train.agents=2"]
    run_training(app_cfg("train", over), tmp_path / "whole")

    def kill(counters):
        if counters[1]["done"]:
            raise Interrupt

    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path / "killed", on_round=kill)
    done = [p for p in (tmp_path / "killed" / "1_seed:1").rglob("*") if p.is_file()]
    stamps = {p: p.stat().st_mtime_ns for p in done}
    run_training(app_cfg("train", [*over, "resume=true"]), tmp_path / "killed")
    assert {p: p.stat().st_mtime_ns for p in done if p.name != "training.json"} == \
        {p: t for p, t in stamps.items() if p.name != "training.json"}
    for d in ("0_seed:0", "1_seed:1"):
        assert_same_run(tmp_path / "killed" / d, tmp_path / "whole" / d)
