"""``algo=td3|sac`` and CAPS through the train app's config: a tiny stage end to end, bit-identical
resume, checkpoints that refuse another algorithm, and a ``policy.pt`` the evaluation runs."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch

from valve_torchrl.agents.rebuild import load_checkpoint_policy
from valve_torchrl.checkpoint import CheckpointError, load_checkpoint
from valve_torchrl.config import ConfigError
from valve_torchrl.controllers.policy import declared, load_policy
from valve_torchrl.training.curriculum import run_training

# Short episodes (30 steps, 3 collector batches of 10 envs x 10 steps) keep each run to a second or
# two: 0.25 x 100 = 25 updates a batch, 75 a round, an odd number, so a resume lands mid-cycle of
# TD3's delay.
TINY = ["grade=I_1", "train.episodes=20", "env.num_envs=10", "env.episode_steps=30", "agent.compile=false",
        "train.progress=false", "train.validate_every=100", "train.checkpoint_every=10", "logger=none"]
CAPS = ["agent.caps.lambda_t=0.5", "agent.caps.lambda_s=0.5", "agent.caps.sigma_s=0.05"]
CAPS_LOSSES = ("loss_caps_temporal", "loss_caps_spatial")
ALGOS = {
    "td3_caps": ["algo=td3", *CAPS],
    "sac": ["algo=sac"],
    "td3": ["algo=td3"],
    "sac_caps": ["algo=sac", *CAPS],
    "ddpg_caps": CAPS,
    # Compiled, the default: SAC's reparameterisation and CAPS's draws are random ops inside the
    # compiled graphs (Inductor's own seeds from the global generator), restored on resume too
    "sac_caps_compiled": ["algo=sac", *CAPS, "agent.compile=true"],
}
LOSSES = {"td3_caps": ("loss_actor", "loss_qvalue", *CAPS_LOSSES), "sac": ("loss_actor", "loss_qvalue", "loss_alpha"),
          "td3": ("loss_actor", "loss_qvalue"), "sac_caps": ("loss_actor", "loss_qvalue", "loss_alpha", *CAPS_LOSSES),
          "ddpg_caps": ("loss_actor", "loss_value", *CAPS_LOSSES),
          "sac_caps_compiled": ("loss_actor", "loss_qvalue", "loss_alpha", *CAPS_LOSSES)}
# Each case trains three times (whole, killed, resumed): three in the fast suite (TD3 with CAPS, SAC
# without, SAC with CAPS compiled: about 20 s), the other combinations in the slow one, to keep the
# fast suite fast.
FAST = ("td3_caps", "sac", "sac_caps_compiled")
CASES = [name if name in FAST else pytest.param(name, marks=pytest.mark.slow) for name in ALGOS]


class Interrupt(Exception):
    pass


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


@pytest.mark.parametrize("name", CASES)
def test_a_tiny_stage_trains_and_resumes_bit_for_bit(name, app_cfg, tmp_path):
    algo = ALGOS[name]
    over = [*(o for o in TINY if not (o.startswith("agent.compile=") and any(a.startswith("agent.compile=") for a in algo))),
            *algo]
    summary = run_training(app_cfg("train", over), tmp_path / "whole")
    assert summary["stages"][0]["episodes"] == 20 and summary["stages"][0]["updates"] == 150
    rows = _rows(tmp_path / "whole" / "metrics.csv")
    assert all(float(rows[-1][k]) == float(rows[-1][k]) for k in LOSSES[name])  # columns present, not NaN
    assert all(float(rows[-1][k]) > 0 for k in CAPS_LOSSES if k in LOSSES[name])  # the CAPS terms are on
    ckpt = load_checkpoint(tmp_path / "whole" / "checkpoint.pt")
    assert ckpt["signature"]["algo"] == name.removesuffix("_compiled").removesuffix("_caps")

    def kill(counters):
        if counters["episodes"] == 10:  # after the checkpoint at 10 episodes (75 updates)
            raise Interrupt

    with pytest.raises(Interrupt):
        run_training(app_cfg("train", over), tmp_path / "killed", on_round=kill)
    run_training(app_cfg("train", [*over, "resume=true"]), tmp_path / "killed")
    a, b = ckpt["loss"], load_checkpoint(tmp_path / "killed" / "checkpoint.pt")["loss"]
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert _rows(tmp_path / "killed" / "metrics.csv") == rows
    # policy.pt and the checkpoint's rebuilt policy compute the same commands, (..., 3) -> (..., 1)
    obs = torch.stack([torch.linspace(10, 110, 64), torch.linspace(-50, 50, 64), torch.linspace(-2e3, 2e3, 64)], -1)
    scripted = load_policy(tmp_path / "whole" / "policy.pt")
    rebuilt = load_checkpoint_policy(tmp_path / "whole" / "checkpoint.pt")
    u = scripted(obs)
    assert u.shape == (64, 1) and float(u.min()) >= 0 and float(u.max()) <= 100
    torch.testing.assert_close(u, rebuilt(obs), rtol=0, atol=0)


def test_td3_metrics_average_the_actor_loss_over_its_own_updates(app_cfg, tmp_path):
    """With policy_delay = the updates of a round + 1 the actor never steps in round 1: its loss is NaN."""
    run_training(app_cfg("train", [*TINY, "algo=td3", "algo.policy_delay=76", "train.episodes=10"]), tmp_path)
    row = _rows(tmp_path / "metrics.csv")[0]
    assert row["loss_actor"] == "nan" and float(row["loss_qvalue"]) > 0


@pytest.mark.parametrize(("source", "target", "found"), [
    ([], ["algo=td3"], "'ddpg'"), (["algo=td3"], ["algo=sac"], "'td3'"), (["algo=sac"], [], "'sac'"),
])
def test_a_checkpoint_of_another_algorithm_is_refused_and_nothing_written(source, target, found, app_cfg, tmp_path):
    run_training(app_cfg("train", [*TINY, "train.episodes=10", *source]), tmp_path / "a")
    src = tmp_path / "a" / "checkpoint.pt"
    good = src.read_bytes()
    with pytest.raises(CheckpointError, match=rf"algo: checkpoint has {found}, this run needs"):
        run_training(app_cfg("train", [*TINY, "train.episodes=10", *target, f"init_from={src}"]), tmp_path / "b")
    assert src.read_bytes() == good
    assert not (tmp_path / "b" / "checkpoint.pt").exists()


def test_the_sac_policy_runs_in_the_evaluation(app_cfg, tmp_path):
    run_training(app_cfg("train", [*TINY, "algo=sac", "train.episodes=10"]), tmp_path / "train")
    from valve_torchrl.evaluation import run_evaluation

    plan = app_cfg("evaluate", ["experiment=expt1_constant", "controllers=[pid,ddpg]",
                                f"policy={tmp_path / 'train' / 'policy.pt'}", "sim.duration=100", "figures=false"])
    res = run_evaluation(plan, tmp_path / "eval")
    assert set(res) == {"pid", "ddpg"}


@pytest.mark.parametrize(("override", "key"), [
    ("agent.caps.lambda_t=-1", "agent.caps.lambda_t"),
    ("agent.caps.lambda_s=0.5", "agent.caps.sigma_s"),  # a spatial term needs sigma_s > 0
    ("agent.caps.sigma_s=-0.1", "agent.caps.sigma_s"),
])
def test_bad_caps_values_are_refused_naming_the_key_and_nothing_written(override, key, app_cfg, tmp_path):
    with pytest.raises(ConfigError, match=rf"^{key} must be"):
        run_training(app_cfg("train", [*TINY, override]), tmp_path)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(("algo", "override", "key"), [
    ("td3", "algo.policy_delay=0", "algo.policy_delay"),
    ("td3", "algo.noise_clip=-0.1", "algo.noise_clip"),
    ("td3", "algo.loss_function=huber", "algo.loss_function"),
    ("sac", "algo.alpha_init=0", "algo.alpha_init"),
    ("sac", "algo.lr_alpha=-1", "algo.lr_alpha"),
])
def test_bad_algorithm_values_are_refused_naming_the_key_and_nothing_written(algo, override, key, app_cfg,
                                                                             tmp_path):
    with pytest.raises(ConfigError, match=rf"^{key} must be"):
        run_training(app_cfg("train", [*TINY, f"algo={algo}", override]), tmp_path)
    assert not any(tmp_path.iterdir())


def test_the_algo_group_composes_each_option_with_its_own_schema(compose_cfg, app_cfg):
    from hydra.errors import ConfigCompositionException

    assert app_cfg("train", []).cfg.algo.name == "ddpg"
    sac = app_cfg("train", ["algo=sac"]).cfg
    assert type(sac.algo).__name__ == "SACAlgoConfig" and sac.exploration.kind == "none"
    assert app_cfg("train", ["algo=sac", "exploration=ou"]).cfg.exploration.kind == "ou"  # the command line wins
    assert app_cfg("train", ["algo=td3", "algo.policy_delay=3"]).cfg.algo.policy_delay == 3
    with pytest.raises(ConfigCompositionException, match=r"algo.policy_delay"):  # a TD3 key on DDPG's schema
        compose_cfg("train", ["algo=ddpg", "algo.policy_delay=3"])
    with pytest.raises(ConfigCompositionException):
        compose_cfg("train", ["algo=ppo"])


def test_resuming_with_another_algorithm_is_refused_and_the_checkpoint_kept(app_cfg, tmp_path):
    run_training(app_cfg("train", [*TINY, "train.episodes=10", "algo=td3"]), tmp_path)
    good = (tmp_path / "checkpoint.pt").read_bytes(), (tmp_path / "metrics.csv").read_bytes()
    # The resume's config check (training.resume) names the algorithm before the checkpoint's
    # signature is read; init_from (above) meets the signature's refusal.
    with pytest.raises(ConfigError, match=r"(?s)resume=true refuses.*algo.name: 'td3' on disk, 'sac' now"):
        run_training(app_cfg("train", [*TINY, "train.episodes=20", "algo=sac", "resume=true"]), tmp_path)
    assert ((tmp_path / "checkpoint.pt").read_bytes(), (tmp_path / "metrics.csv").read_bytes()) == good


# ------------------------------------------------------------ the algorithms under reading=author_code
# One env, one update a step (the author's schedule), 30-step episodes; keep_at below any return keeps
# the agent after episode 1, so policy.pt is the kept actor, not the last one.
AUTHOR = ["reading=author_code", "grade=I_1", "env.episode_steps=30", "agent.compile=false", "train.progress=false",
          "logger=none", "train.validate_every=1000", "train.keep_at=-1e9", "train.keep_stop_at=null",
          "train.checkpoint_every=1"]
AUTHOR_FACE = {"command_map": "identity", "obs_norm": False, "error_integral": "euler"}
OBS = torch.tensor([[50.0, 20.0, 400.0], [90.0, -30.0, -900.0], [30.0, 5.0, 10.0]])


def _td3_linear(kept: dict) -> torch.Tensor:
    """The author's actor FC(3) -> tanh -> FC(1) on the raw observation: the command in %, unclipped."""
    w1, b1, w2, b2 = (kept[f"module.0.module.{k}"] for k in ("0.weight", "0.bias", "2.weight", "2.bias"))
    return torch.tanh(OBS @ w1.T + b1) @ w2.T + b2


def _sac_identity(kept: dict) -> torch.Tensor:
    """SAC's deterministic mode on the raw observation: the loc half of its MLP through the safe tanh,
    mapped to Bounded(0, 100), the command in %."""
    w1, b1, w2, b2 = (kept[f"module.0.module.0.{k}"] for k in ("0.weight", "0.bias", "2.weight", "2.bias"))
    loc = (torch.tanh(OBS @ w1.T + b1) @ w2.T + b2)[..., :1]
    return 100.0 * (torch.tanh(loc).clamp(-1 + 1e-6, 1 - 1e-6) + 1.0) / 2.0


@pytest.mark.parametrize(("over", "head", "bounds", "expected"), [
    (["algo=td3", *CAPS], "linear", (-float("inf"), float("inf")), _td3_linear),
    (["algo=sac", "agent.actor.head=tanh", "valve.clip=true"], "tanh", (0.0, 100.0), _sac_identity),
], ids=["td3_caps", "sac_clip"])
def test_each_algorithm_trains_under_the_author_code_reading_and_exports_its_kept_actor(over, head, bounds, expected,
                                                                                       app_cfg, tmp_path):
    cfg = [*AUTHOR, *over, "train.episodes=3"]
    run_training(app_cfg("train", cfg), tmp_path / "whole")
    ckpt = load_checkpoint(tmp_path / "whole" / "checkpoint.pt")
    sig, kept = ckpt["signature"], ckpt["kept"]
    assert (sig["algo"], sig["actor_head"], (sig["action_low"], sig["action_high"])) == (over[0][5:], head, bounds)
    assert kept["episode"] == 1
    policy = load_policy(tmp_path / "whole" / "policy.pt")
    assert declared(policy) == {"head": head, **AUTHOR_FACE}
    with torch.no_grad():
        torch.testing.assert_close(policy(OBS), expected(kept["actor"]), rtol=1e-6, atol=1e-5)
        torch.testing.assert_close(load_checkpoint_policy(tmp_path / "whole" / "checkpoint.pt")(OBS), policy(OBS),
                                   rtol=0, atol=0)

    def kill(counters):
        if counters["episodes"] == 2:
            raise Interrupt

    with pytest.raises(Interrupt):
        run_training(app_cfg("train", cfg), tmp_path / "killed", on_round=kill)
    run_training(app_cfg("train", [*cfg, "resume=true"]), tmp_path / "killed")
    again = load_checkpoint(tmp_path / "killed" / "checkpoint.pt")
    assert ckpt["loss"].keys() == again["loss"].keys()
    assert all(torch.equal(ckpt["loss"][k], again["loss"][k]) for k in ckpt["loss"])
    assert all(torch.equal(kept["actor"][k], again["kept"]["actor"][k]) for k in kept["actor"])
    assert _rows(tmp_path / "killed" / "metrics.csv") == _rows(tmp_path / "whole" / "metrics.csv")


@pytest.mark.parametrize(("over", "found"), [
    ([], r"^agent.actor.head must be 'tanh' with algo=sac"),  # the reading's linear head
    (["agent.actor.head=tanh"], r"agent.actor.head=tanh bounds the action to its spec"),  # its Unbounded spec
])
def test_sac_under_the_author_code_reading_is_refused_naming_the_key_and_nothing_written(over, found, app_cfg,
                                                                                        tmp_path):
    with pytest.raises(ConfigError, match=found):
        run_training(app_cfg("train", [*AUTHOR, "algo=sac", *over]), tmp_path)
    assert not any(tmp_path.iterdir())


def test_sac_refuses_an_unbounded_spec_in_the_builder_too():
    from valve_torchrl.agents.builder import ACTORS
    from valve_torchrl.config import ActorConfig
    from valve_torchrl.envs import COMMAND_MAPS

    with pytest.raises(ConfigError, match=r"algo=sac bounds the action to its spec.*valve.clip=true"):
        ACTORS.get("sac")(COMMAND_MAPS.get("identity")(False).spec((1,)), ActorConfig(), 3)
