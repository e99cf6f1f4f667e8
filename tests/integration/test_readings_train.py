"""The two readings through the apps' configs: training under reading=author_code, its kept agent,
its policy.pt and checkpoint, the evaluation's valve, and the bad inputs of the new keys."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from valve_torchrl.agents.rebuild import load_checkpoint_policy
from valve_torchrl.checkpoint import CheckpointError, load_checkpoint
from valve_torchrl.config import ConfigError
from valve_torchrl.controllers.policy import declared, load_policy
from valve_torchrl.evaluation import run_evaluation
from valve_torchrl.training.curriculum import run_training

# One env, one update per step: 150 updates an episode, so a few episodes and the eager update.
AUTHOR = ["reading=author_code", "grade=I_1", "agent.compile=false", "train.progress=false", "logger=none",
          "train.validate_every=1000"]
FD = 3.524 * 0.1  # grade I.1
OBS = torch.tensor([[50.0, 20.0, 400.0], [90.0, -30.0, -900.0], [30.0, 5.0, 10.0]])


def test_author_code_composes_every_item_and_paper_text_none(app_cfg):
    cfg = app_cfg("train", ["reading=author_code"]).cfg
    assert (cfg.reading, cfg.agent.actor.head, cfg.env.command_map, cfg.env.reset) == (
        "author_code", "linear", "identity", "output_bias")
    assert (cfg.valve.clip, cfg.valve.boundary, cfg.reward.max_flow, cfg.reward.stop_at_min) == (False, "zero", 120.0, False)
    assert (cfg.exploration.sigma_pct, cfg.exploration.decay, cfg.train.keep, cfg.train.keep_at, cfg.train.keep_stop_at,
            cfg.train.keep_window) == (0.3, 0.0, "first_above", 700.0, 730.0, 50)
    assert (cfg.env.obs_norm, cfg.env.num_envs, cfg.agent.utd, cfg.agent.collect_steps) == (False, 1, 1.0, 1)
    assert (cfg.reward.kind, cfg.reward.penalty_adds, cfg.env.error_integral) == ("hybrid_max", True, "euler")
    # the default is the paper's text: every switch at the value it had before the readings existed
    base = app_cfg("train", []).cfg
    assert (base.reading, base.agent.actor.head, base.env.command_map, base.env.reset, base.valve.clip,
            base.valve.boundary, base.reward.max_flow, base.reward.stop_at_min, base.reward.kind,
            base.reward.penalty_adds, base.exploration.sigma_pct, base.exploration.decay, base.train.keep,
            base.env.obs_norm, base.env.error_integral, base.env.num_envs, base.agent.utd,
            base.agent.collect_steps) == ("paper_text", "tanh", "affine", "rest", True, "stick", 200.0, True,
                                          "hybrid", False, 1.5, 1e-5, "last", True, "continuous", 50, 0.25, 10)
    # one item alone, on top of the other reading: the key wins over the reading option
    one = app_cfg("train", ["reading=author_code", "valve.clip=true", "agent.actor.head=tanh"]).cfg
    assert one.valve.clip and one.agent.actor.head == "tanh" and one.env.reset == "output_bias"
    # every stage of a curriculum carries the reading, with its own grade's friction
    plan = app_cfg("train", ["reading=author_code", "curriculum=graded"])
    assert all(s.valve.clip is False and s.env.reset == "output_bias" for s in plan.stage_cfgs)
    assert [s.valve.fS for s in plan.stage_cfgs][::3] == pytest.approx([0.84, 4.2, 8.4])
    # the other apps get the valve keys only
    ev = app_cfg("evaluate", ["reading=author_code"]).cases[0].cfg
    assert (ev.reading, ev.valve.clip, ev.valve.boundary, ev.sim.y0) == ("author_code", False, "zero", None)


def test_the_author_schedule_updates_once_per_agent_step(app_cfg, tmp_path):
    """Item 8: one env, one frame a batch, one update after every stored frame once the buffer holds
    a batch: updates = frames - (batch_size - 1), counted by hand from the schedule."""
    over = ["reading=author_schedule", "grade=I_1", "agent.compile=false", "train.progress=false", "logger=none",
            "train.validate_every=1000", "train.episodes=2", "env.episode_steps=100"]
    stage = run_training(app_cfg("train", over), tmp_path)["stages"][0]
    batch = app_cfg("train", over).cfg.agent.batch_size
    assert stage["frames"] == 2 * 100  # one env, two episodes of 100 agent steps
    assert stage["updates"] == stage["frames"] - (batch - 1)


def test_skipping_the_collectors_self_copy_changes_nothing(app_cfg, tmp_path, monkeypatch):
    """The collector acts through the agent's own policy here, so training.stage.weight_publisher
    calls nothing; forcing TorchRL's update_policy_weights_ after every batch trains the same run."""
    from torchrl.collectors import Collector

    from valve_torchrl.training import stage as stage_module

    over = ["reading=author_schedule", "grade=I_1", "agent.compile=false", "train.progress=false", "logger=none",
            "train.validate_every=1000", "train.episodes=2", "env.episode_steps=100"]
    calls = []
    real = Collector.update_policy_weights_
    monkeypatch.setattr(Collector, "update_policy_weights_",
                        lambda self, *a, **k: (calls.append(1), real(self, *a, **k))[1])
    run_training(app_cfg("train", over), tmp_path / "skipped")
    assert not calls  # the agent's own tensors: nothing to copy
    monkeypatch.setattr(stage_module, "weight_publisher", lambda collector, policy: collector.update_policy_weights_)
    run_training(app_cfg("train", over), tmp_path / "copied")
    assert len(calls) == 200  # every batch of one frame
    a, b = (load_checkpoint(tmp_path / d / "checkpoint.pt")["loss"] for d in ("skipped", "copied"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_the_publisher_calls_the_collector_when_it_acts_through_a_copy():
    """A collector acting through copies of the policy's tensors (another device, a cast) gets its update."""
    import copy
    from types import SimpleNamespace

    from valve_torchrl.training.stage import weight_publisher

    policy = torch.nn.Linear(3, 1)
    called = []
    collector = SimpleNamespace(policy=copy.deepcopy(policy), update_policy_weights_=lambda: called.append(1))
    weight_publisher(collector, policy)()
    assert called == [1]
    collector.policy = torch.nn.Sequential(policy)  # wraps the policy itself: its own tensors
    weight_publisher(collector, policy)()
    assert called == [1]


def test_the_first_agent_above_keep_at_is_kept_in_policy_pt_and_the_checkpoint(app_cfg, tmp_path, caplog):
    # keep_at below any return: the agent after episode 1 is kept; three episodes in all.
    over = [*AUTHOR, "train.episodes=3", "train.keep_at=-1e9", "train.keep_stop_at=null"]
    summary = run_training(app_cfg("train", over), tmp_path)
    stage = json.loads((tmp_path / "stage.json").read_text())
    assert (stage["keep"], stage["kept_episode"], stage["episodes"]) == ("first_above", 1, 3)
    assert summary["stages"][0]["kept_episode"] == 1
    ckpt = load_checkpoint(tmp_path / "checkpoint.pt")
    assert ckpt["kept"]["episode"] == 1
    final = {k[len("actor_network_params."):]: v for k, v in ckpt["loss"].items() if k.startswith("actor_network_params.")}
    kept = ckpt["kept"]["actor"]
    assert set(final) == set(kept) and any(not torch.equal(final[k], kept[k]) for k in kept)  # it trained on

    policy = load_policy(tmp_path / "policy.pt")
    assert declared(policy) == {"head": "linear", "command_map": "identity", "obs_norm": False,
                                "error_integral": "euler"}
    with torch.no_grad():
        # policy.pt is the kept actor: FC(3) -> tanh -> FC(1) on the raw observation, the command in %
        w1, b1, w2, b2 = (kept[f"module.0.module.{k}"] for k in ("0.weight", "0.bias", "2.weight", "2.bias"))
        expected = torch.tanh(OBS @ w1.T + b1) @ w2.T + b2
        torch.testing.assert_close(policy(OBS), expected, rtol=1e-6, atol=1e-5)
        # policy=checkpoint.pt rebuilds the same policy, weights only
        torch.testing.assert_close(load_checkpoint_policy(tmp_path / "checkpoint.pt")(OBS), policy(OBS), rtol=0, atol=0)
    sig = ckpt["signature"]
    assert (sig["action_low"], sig["action_high"]) == (-math.inf, math.inf)
    assert sig["obs_loc"] == [0.0, 0.0, 0.0] and sig["obs_scale"] == [1.0, 1.0, 1.0]

    # The file declares the valve it was trained on (the author's: no clip, the zero boundary), and so
    # does its rebuild; an evaluation on another valve says so, one on the same valve does not
    rebuilt = load_checkpoint_policy(tmp_path / "checkpoint.pt")
    for module in (policy, rebuilt):
        assert (module.valve_clip, module.valve_boundary) == (False, "zero")
    warned = "the policy was trained on the valve with valve.clip=False valve.boundary=zero, and runs here on " \
             "valve.clip=True valve.boundary=stick"
    for reading, expect in (("paper_text", True), ("author_code", False)):
        caplog.clear()
        with caplog.at_level("WARNING", logger="valve_torchrl.evaluation"):
            run_evaluation(app_cfg("evaluate", [f"reading={reading}", "experiment=expt1_constant", "controller=ddpg",
                                                f"policy={tmp_path / 'policy.pt'}", "sim.duration=20", "figures=false"]),
                           tmp_path / f"eval_{reading}")
        assert (warned in caplog.text) is expect, (reading, caplog.text)


def test_the_stage_stops_when_the_running_mean_reaches_keep_stop_at(app_cfg, tmp_path):
    over = [*AUTHOR, "train.episodes=5", "train.keep_at=-1e9", "train.keep_stop_at=-1e9"]
    run_training(app_cfg("train", over), tmp_path)
    stage = json.loads((tmp_path / "stage.json").read_text())
    assert stage["episodes"] == 1 and stage["kept_episode"] == 1 and not stage["promoted"]
    assert "train.keep_stop_at = -1e+09 at episode 1" in stage["reason"]


def test_resumed_author_run_keeps_its_kept_agent(app_cfg, tmp_path):
    over = [*AUTHOR, "train.episodes=2", "train.keep_at=-1e9", "train.keep_stop_at=null", "train.checkpoint_every=1"]

    class Interrupt(Exception):
        pass

    def kill(counters):
        if counters["episodes"] == 1:
            raise Interrupt

    run_training(app_cfg("train", over), tmp_path / "whole")
    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path / "killed", on_round=kill)
    run_training(app_cfg("train", [*over, "resume=true"]), tmp_path / "killed")
    a, b = (load_checkpoint(tmp_path / d / "checkpoint.pt")["kept"] for d in ("whole", "killed"))
    assert a["episode"] == b["episode"] == 1
    assert all(torch.equal(a["actor"][k], b["actor"][k]) for k in a["actor"])


def test_a_checkpoint_from_before_the_reading_keys_still_warm_starts(app_cfg, tmp_path):
    short = ["grade=I_1", "train.episodes=10", "env.num_envs=10", "agent.compile=false", "train.progress=false",
             "logger=none"]
    run_training(app_cfg("train", short), tmp_path / "a")
    old = load_checkpoint(tmp_path / "a" / "checkpoint.pt")
    for key in ("command_map", "obs_norm", "error_integral"):
        del old["signature"][key]
    old.pop("kept")
    torch.save(old, tmp_path / "old.pt")
    run_training(app_cfg("train", [*short, f"init_from={tmp_path / 'old.pt'}"]), tmp_path / "b")
    assert (tmp_path / "b" / "policy.pt").is_file()
    # ... and its policy rebuilds as the paper's reading
    torch.testing.assert_close(load_checkpoint_policy(tmp_path / "old.pt")(OBS),
                               load_policy(tmp_path / "a" / "policy.pt")(OBS), rtol=0, atol=0)
    # a paper-text checkpoint does not warm-start the author's networks: refused, saying what differs
    with pytest.raises(CheckpointError, match=r"(?s)actor_head: checkpoint has 'tanh', this run needs 'linear'.*"
                                              r"command_map: checkpoint has 'affine', this run needs 'identity'"):
        run_training(app_cfg("train", [*AUTHOR, "train.episodes=1", f"init_from={tmp_path / 'old.pt'}"]), tmp_path / "c")


@pytest.mark.parametrize(("reading", "u", "x_end"), [("paper_text", 100.0, 100.0 - 3.524),
                                                     ("author_code", 120.0, 120.0 - 3.524)])
def test_the_evaluation_valve_follows_valve_clip_and_starts_at_rest(reading, u, x_end, app_cfg, tmp_path):
    plan = app_cfg("evaluate", [f"reading={reading}", "experiment=expt1_constant", "controller=open_loop",
                                f"controller.u={u}", "sim.duration=50", "figures=false", "noise=none"])
    run_evaluation(plan, tmp_path)
    lines = (tmp_path / "trace.csv").read_text().splitlines()
    cols = lines[0].split(",")
    first, last = dict(zip(cols, lines[1].split(","), strict=True)), dict(zip(cols, lines[-1].split(","), strict=True))
    assert float(first["y"]) == 0.0  # Expt-1 starts at rest at y0 = 0: no bias in the evaluation
    assert float(last["x"]) == pytest.approx(x_end, abs=1e-9)  # the valve stops fS short of the command


def test_a_command_past_the_travel_is_refused_where_the_valve_clips(app_cfg, tmp_path):
    # Under the paper's clipped valve a 120 % open-loop command is a mistake (issue 18: refused,
    # naming the key, nothing written); the author's unclipped valve takes it (above).
    plan = app_cfg("evaluate", ["reading=paper_text", "experiment=expt1_constant", "controller=open_loop",
                                "controller.u=120", "sim.duration=50", "figures=false", "noise=none"])
    with pytest.raises(ConfigError, match=r"^controller\.u must be in \[0, 100\]"):
        run_evaluation(plan, tmp_path)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(("override", "match"), [
    ("agent.actor.head=tanh", r"agent\.actor\.head=tanh bounds the action to its spec"),
    ("env.reset=warm", r"env\.reset must be one of \['rest', 'output_bias'\], got 'warm'"),
    ("env.command_map=logistic", r"env\.command_map must be one of \['affine', 'identity'\]"),
    ("env.error_integral=trapezoid", r"env\.error_integral must be one of \['continuous', 'euler'\]"),
    ("train.keep=best", r"train\.keep must be one of \['last', 'first_above'\]"),
    ("valve.boundary=slip", r"valve\.boundary must be one of \['stick', 'zero'\], got 'slip'"),
    ("reward.min_flow=150", r"reward\.min_flow must be < reward\.max_flow = 120"),
    ("train.keep_window=0", r"train\.keep_window must be >= 1 \(episodes\)"),
    ("train.keep_stop_at=600", r"train\.keep_stop_at must be >= train\.keep_at = 700"),  # would stop before keeping
])
def test_bad_reading_keys_are_refused_naming_the_key_and_nothing_written(override, match, app_cfg, tmp_path):
    with pytest.raises(ConfigError, match=match):
        run_training(app_cfg("train", [*AUTHOR, "train.episodes=1", override]), tmp_path)
    assert not any(tmp_path.iterdir())


def test_a_bad_valve_boundary_is_refused_by_the_evaluation_too(app_cfg, tmp_path):
    with pytest.raises(ConfigError, match=r"valve\.boundary must be one of"):
        run_evaluation(app_cfg("evaluate", ["valve.boundary=slip", "sim.duration=10", "figures=false"]), tmp_path)
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_train_app_runs_the_graded_curriculum_under_author_code(tmp_path):
    """``python -m valve_torchrl.train reading=author_code curriculum=graded`` (one episode a stage)."""
    root = Path(__file__).resolve().parents[2]
    res = subprocess.run([sys.executable, "-m", "valve_torchrl.train", "reading=author_code", "curriculum=graded",
                          "curriculum.budget_scale=0.001", "agent.compile=false", "logger=none",
                          "train.progress=false", f"hydra.run.dir={tmp_path}"],
                         cwd=root, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    training = json.loads((tmp_path / "training.json").read_text())
    assert [s["grade"] for s in training["stages"]] == ["I_1", "I_2", "II", "III", "IV", "V", "VI"]
    assert declared(load_policy(tmp_path / "policy.pt"))["command_map"] == "identity"


# ---- a group chosen on the command line under a reading (the reading comes after the groups)
def _checked(overrides: list[str], config_name: str = "train"):
    """Compose as the app does, then run the app's check on Hydra's own choices and overrides."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from valve_torchrl.config import CONF_DIR
    from valve_torchrl.entry import check_reading_keeps_choices

    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name=config_name, overrides=overrides, return_hydra_config=True)
            check_reading_keeps_choices(cfg, config_name, dict(cfg.hydra.runtime.choices),
                                        list(cfg.hydra.overrides.task))
            return cfg
    finally:
        GlobalHydra.instance().clear()


@pytest.mark.parametrize(("overrides", "message"), [
    # conf/reward/discrete.yaml sets kind: discrete; reading/train/author_code.yaml sets kind: hybrid_max
    (["reading=author_code", "reward=discrete"],
     "reward=discrete sets reward.kind=discrete, but reading/train=author_code sets reward.kind=hybrid_max"),
    # the train app's side of the reading alone, on the paper's: the same option sets it
    (["reading=paper_text", "reading/train=author_code", "reward=discrete"],
     "reward=discrete sets reward.kind=discrete, but reading/train=author_code sets reward.kind=hybrid_max"),
    # conf/reward/continuous.yaml sets kind: continuous and the continuous reward's scale keys
    (["reading=author_code", "reward=continuous", "seed=3"], "reward=continuous sets reward.kind=continuous"),
    # under algo=sac the default exploration is none: exploration=ou is a choice, though ou is the
    # config's own default, and the reading's OU values replaced its 1.5 % silently
    (["reading=author_exploration", "algo=sac", "exploration=ou"],
     "exploration=ou sets exploration.decay=1e-05, but reading/train=author_exploration sets exploration.decay=0.0"),
])
def test_a_group_choice_the_reading_would_replace_is_refused_with_its_remedy(overrides, message):
    with pytest.raises(ConfigError, match="Pass the key on the command line too") as err:
        _checked(overrides)
    assert message in str(err.value)


def test_a_group_choice_the_reading_keeps_or_a_key_restores_composes_as_asked():
    # the remedy: the key on the command line applies after the reading
    cfg = _checked(["reading=author_code", "reward=discrete", "reward.kind=discrete"])
    assert (cfg.reward.kind, cfg.reward.name, cfg.reward.max_flow, cfg.reward.stop_at_min) == (
        "discrete", "discrete", 120.0, False)  # the author's stop (item 4) on the chosen reward
    # a key given on the command line is what the user asked for, even where it is neither
    cfg = _checked(["reading=author_code", "reward=discrete", "reward.kind=continuous"])
    assert (cfg.reward.kind, cfg.reward.name) == ("continuous", "discrete")
    # algo=sac chooses exploration=none through its defaults list: the reading's noise keys change
    # nothing on a run without noise, so that choice is not refused, nor the same one made explicit
    for over in (["algo=sac"], ["algo=sac", "exploration=none"]):
        cfg = _checked(["reading=author_code", *over])
        assert (cfg.exploration.kind, cfg.exploration.sigma_pct) == ("none", 0.3)
    # item 4 alone sets only the stop, which reward=discrete leaves at the default option's 200
    cfg = _checked(["reading=author_stop", "reward=discrete"])
    assert (cfg.reward.kind, cfg.reward.max_flow, cfg.reward.stop_at_min) == ("discrete", 120.0, False)
    # groups the reading does not set, and the paper's reading (it sets only the valve's two keys)
    assert _checked(["reading=author_code", "obs=history", "algo=td3"]).obs.kind == "history"
    assert _checked(["reward=discrete", "exploration=none"]).reward.kind == "discrete"
    assert _checked(["reading=author_code", "experiment=expt1_constant"], "evaluate").valve.clip is False


@pytest.mark.parametrize("reading", ["paper_text", "author_code", "author_head", "author_valve", "author_reset",
                                     "author_stop", "author_exploration", "author_keep", "author_obs_norm",
                                     "author_schedule", "author_code_rounds"])
def test_every_reading_composes_with_the_default_groups(reading):
    assert _checked([f"reading={reading}"]).reading == reading


def test_the_train_app_refuses_the_replaced_choice_before_writing_results(tmp_path):
    run_dir = tmp_path / "run"
    res = subprocess.run([sys.executable, "-m", "valve_torchrl.train", "reading=author_code", "reward=discrete",
                          "train.progress=false", f"hydra.run.dir={run_dir}"],
                         capture_output=True, text=True, timeout=300, cwd=Path(__file__).parents[2])
    assert res.returncode == 1
    assert "ConfigError: reward=discrete sets reward.kind=discrete" in res.stderr and "Traceback" not in res.stderr
    written = {str(p.relative_to(run_dir)) for p in run_dir.rglob("*") if p.is_file()}
    assert written <= {"train.log", ".hydra/config.yaml", ".hydra/hydra.yaml", ".hydra/overrides.yaml"}
