"""The issue's list of bad numbers, each through the app's own path: refused first, the key named.

Each case composes the app's config with the override (as the command line does), runs the app's
work function into an empty directory, and checks the ``ConfigError`` and that nothing was
written. ``tests/unit/test_numeric_probe.py`` probes every numeric key the same way, at the
validation step alone.
"""

from __future__ import annotations

import pytest
import torch

from valve_torchrl.agents.export import export_face
from valve_torchrl.config import ConfigError
from valve_torchrl.evaluation import run_evaluation
from valve_torchrl.training.curriculum import run_training

TRAIN = ["grade=I_1", "train.episodes=10", "env.num_envs=10", "agent.compile=false", "train.progress=false",
         "logger=none"]
EVAL = ["experiment=expt1_constant", "sim.duration=20", "figures=false"]
NO_CUDA = pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")


@pytest.mark.parametrize(("override", "match"), [
    ("plant.L=inf", r"^plant.L must be a finite number >= 0 s, got inf"),  # was RuntimeError: zeros
    ("plant.k=inf", r"^plant.k must be a finite number > 0"),  # was blamed on the PID
    ("plant.T=inf", r"^plant.T must be a finite number > 0 s"),
    ("agent.dt=inf", r"^agent.dt must be a finite number > 0 s, got inf"),  # was OverflowError
    ("agent.dt=nan", r"^agent.dt must be a finite number > 0 s, got nan"),  # lost the key
    ("curriculum.budget_scale=inf", r"^curriculum.budget_scale must be a finite number > 0, got inf"),
    ("agent.lr_actor=inf", r"^agent.lr_actor must be a finite number > 0, got inf"),  # failed mid-training
    ("agent.lr_critic=inf", r"^agent.lr_critic must be a finite number > 0, got inf"),
    ("reward.scale=inf", r"^reward.scale must be a finite number > 0"),
    ("exploration.sigma_pct=inf", r"^exploration.sigma_pct must be a finite number >= 0"),
    ("env.obs_scale=[25,25,nan]", r"^env.obs_scale must be a finite number > 0, got nan at index 2"),
    ("agent.utd=1e-9", r"^agent.utd must be large enough for one update per collector batch of 100 frames"),
    # a batch does round(utd x frames) updates: 0.65 a batch of 100 frames trained at 0.01, silently
    ("agent.utd=0.0065", r"^agent.utd must be within 10% of the rate a full collector batch of 100 frames trains "
                         r"at .*: agent.utd x 100 = 0.65 rounds to 1, 0.01 updates per frame, 54% off; e.g. 0.01, "
                         r"got 0.0065"),
    ("agent.utd=0.255", None),  # 25.5 rounds to 26 (0.26 a frame, 2% off): accepted
    ("train.validation_duration=0.15", r"^train.validation_duration = 0.15 s must be a positive whole multiple of sim.dt"),
    ("train.validation_duration=inf", r"^train.validation_duration must be a finite number > 0 s"),
    ("train.validation_y0=nan", r"^train.validation_y0 must be a finite number >= 0"),
    ("train.validation_r=30", r"^train.validation_r must be different from train.validation_y0 = 30.0"),
    ("agent.batch_size=128", None),  # accepted: a control case of the same path
    ("agent.buffer_size=32", r"^agent.batch_size must be <= agent.buffer_size = 32"),
    ("seed=-1", r"^seed must be in \[0, 4.29497e\+09\), got -1"),
    pytest.param("sim.device=cuda", r"^sim.device is 'cuda', but torch finds no CUDA device here", marks=NO_CUDA),
    pytest.param("env.device=cuda", r"^env.device is 'cuda', but torch finds no CUDA device here", marks=NO_CUDA),
    ("sim.device=tpu", r"^sim.device must be cpu, cuda, cuda:N or auto, got 'tpu'"),
    # the critic's widths: refused before any stage directory exists (it was a ValueError after one)
    ("agent.critic.action_cells=30", r"^agent.critic.action_cells must be the state path's last width, "
                                     r"agent.critic.state_cells\[-1\] = 25"),
    ("agent.critic.state_cells=[]", r"^agent.critic.state_cells must be a non-empty list of widths >= 1, got \[\]"),
])
def test_training_refuses_before_anything_runs(override, match, app_cfg, tmp_path, monkeypatch):
    if match is None:  # the control: the same run passes the checks (stopped before its first round)
        import valve_torchrl.training.stage as stage

        monkeypatch.setattr(stage, "make_stage_env", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("ran")))
        with pytest.raises(RuntimeError, match="ran"):
            run_training(app_cfg("train", [*TRAIN, override]), tmp_path)
        return
    with pytest.raises(ConfigError, match=match):
        run_training(app_cfg("train", [*TRAIN, override]), tmp_path)
    assert not any(tmp_path.iterdir())


def test_a_validation_key_is_checked_in_every_stage_before_the_first_trains(app_cfg, tmp_path):
    """The validation step runs after each stage; its keys were checked only then (after training)."""
    over = [*TRAIN, "curriculum=graded", "curriculum.stages=[{grade:I_1,episodes:10},{grade:II,episodes:10}]",
            "train.validation_duration=0.05"]
    with pytest.raises(ConfigError, match=r"^train.validation_duration = 0.05 s must be a positive whole multiple"):
        run_training(app_cfg("train", over), tmp_path)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(("override", "match"), [
    ("plant.L=inf", r"^plant.L must be a finite number >= 0 s, got inf"),
    ("plant.k=inf", r"^plant.k must be a finite number > 0"),  # was blamed on the PID
    ("plant.T=inf", r"^plant.T must be a finite number > 0 s"),
    ("sim.duration=inf", r"^sim.duration must be a finite number > 0 s, got inf"),  # was OverflowError
    ("controller.dt=nan", r"^controller.dt must be a finite number > 0 s, got nan"),  # lost the key
    ("valve.fS=inf", r"^valve.fS must be a finite number >= 0"),  # was accepted
    ("controller.Kp=inf", r"^controller.Kp must be a finite number, got inf"),  # was accepted
    ("reference.values=[nan]", r"^reference.values must be a finite number >= 0 .*, got nan at index 0"),
    ("reference.scale=nan", r"^reference.scale must be a finite number > 0"),  # was blamed on the PID
    ("reference.scale=-1", r"^reference.scale must be > 0 .*, got -1.0"),  # was accepted
    ("grade.L=inf", r"^grade.L must be a finite number >= 0 s"),  # plant.L follows it: named as given
    ("controller=capaci controller.a=inf", r"^controller.a must be a finite number > 1"),
    ("controller=open_loop controller.u=150", r"^controller.u must be in \[0, 100\] \(% open; valve.clip=false admits any\), got 150"),
    ("controllers=[pid,capaci] controller.Kd=nan", r"^controller.Kd must be a finite number, got nan"),
    ("zooms=[[100.0,50.0]]", r"^zooms\[0\] must be \[t0, t1\] with t0 < t1"),
    pytest.param("sim.device=cuda", r"^sim.device is 'cuda', but torch finds no CUDA device", marks=NO_CUDA),
])
def test_evaluation_refuses_before_anything_runs(override, match, app_cfg, tmp_path):
    with pytest.raises(ConfigError, match=match):
        run_evaluation(app_cfg("evaluate", [*EVAL, *override.split()]), tmp_path)
    assert not any(tmp_path.iterdir())


def test_training_validates_on_sim_device(app_cfg, monkeypatch):
    """``train`` honours ``sim.device``: the validation step's loop is built where it says."""
    import valve_torchrl.training.stage as stage
    from valve_torchrl.training.curriculum import plan_stages

    (spec,) = plan_stages(app_cfg("train", [*TRAIN, "sim.device=auto"]))
    asked = []
    real = stage.make_plant
    monkeypatch.setattr(stage, "resolve_device", lambda name: asked.append(name) or torch.device("cpu"))
    monkeypatch.setattr(stage, "make_plant", lambda *a, device=None, **k: asked.append(device) or real(*a, device=device, **k))
    env = stage.make_stage_env(spec.cfg, 0)
    agent = stage.make_agent(spec.cfg.agent, spec.cfg.exploration, env.action_spec_unbatched)
    face = export_face(stage.network_signature(spec.cfg, env.action_spec_unbatched))
    val = stage._validation(agent.actor, spec.cfg, env.action_spec_unbatched, face)
    assert asked == ["auto", torch.device("cpu")] and val["iae"] > 0


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_evaluation_on_cuda_matches_the_cpu(app_cfg, tmp_path):
    cpu = run_evaluation(app_cfg("evaluate", EVAL), tmp_path / "cpu")
    gpu = run_evaluation(app_cfg("evaluate", [*EVAL, "sim.device=cuda"]), tmp_path / "cuda")
    assert gpu["pid"]["iae"] == pytest.approx(cpu["pid"]["iae"], rel=1e-9)


def test_train_episodes_under_a_curriculum_is_refused_naming_the_budget_key(app_cfg, tmp_path):
    """train.episodes is a single stage's budget: under a curriculum it was ignored (8430 episodes)."""
    with pytest.raises(ConfigError, match=r"^train.episodes=5 sets a single stage's budget; curriculum=graded .* "
                                          r"curriculum.budget_scale"):
        run_training(app_cfg("train", [*TRAIN[1:], "curriculum=graded", "train.episodes=5"]), tmp_path)
    assert not any(tmp_path.iterdir())
