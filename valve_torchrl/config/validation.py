"""Checks of typed configs before anything runs, with errors that name the key and its allowed range.

Every numeric key's own range (finite, integer where the schema says so, its bounds) is declared
once, in ``config.ranges.RANGES``, and checked by ``check_ranges`` first. What is left here are
the rules that involve more than one key (``valve.fD <= valve.fS``, a period that is a multiple of
``sim.dt``, at least one update per collector batch), the lengths of lists, the devices, and the
plant's own kinds. A key whose values map to code (``reward.kind``, ``exploration.kind``,
``logger.kind``, ``algo.name``, ``controller.kind``) is checked by that code's registry, which
holds the one list of options (``valve_torchrl.registry``); ``training.curriculum.run_training``
and ``evaluation.run_evaluation`` call those checks before anything runs.
"""

from __future__ import annotations

import math

import torch

from valve_torchrl.config.ranges import check_numbers, check_ranges, check_value, range_of
from valve_torchrl.config.schemas import (
    AgentConfig,
    AlgoConfig,
    EnvConfig,
    EvaluateConfig,
    ExplorationConfig,
    NoiseConfig,
    OpenLoopConfig,
    PlantConfig,
    RewardConfig,
    SimConfig,
    TrainConfig,
    ValveConfig,
)
from valve_torchrl.plant.loop import steps_per
from valve_torchrl.plant.process import PROCESSES
from valve_torchrl.plant.signals import Waveform
from valve_torchrl.plant.valve import BOUNDARIES
from valve_torchrl.registry import ConfigError

__all__ = [
    "check_device",
    "check_multiple",
    "check_numbers",
    "check_ranges",
    "require",
    "validate_controller",
    "validate_agent",
    "validate_algo",
    "validate_env",
    "validate_evaluate",
    "validate_noise",
    "validate_physics",
    "validate_reward",
    "validate_train",
]


def require(ok: bool, key: str, rule: str, value) -> None:
    """Raise a ``ConfigError`` naming ``key`` and its allowed range unless ``ok``."""
    if not ok:
        raise ConfigError(f"{key} must be {rule}, got {value!r}")


def check_multiple(period: float, h: float, key: str) -> int:
    """Whole simulator steps in ``period``, or a ``ConfigError`` naming ``key``."""
    try:
        return steps_per(period, h, key)
    except (ValueError, OverflowError) as err:
        raise ConfigError(str(err)) from None


def check_device(name: str, key: str) -> None:
    """``cpu``, ``cuda``, ``cuda:N`` or ``auto`` (CUDA when present); ``cuda`` without CUDA is refused."""
    if name == "auto":
        return
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError, ValueError):
        raise ConfigError(f"{key} must be cpu, cuda, cuda:N or auto, got {name!r}") from None
    if device.type == "cpu":
        return
    if device.type != "cuda":
        raise ConfigError(f"{key} must be cpu, cuda, cuda:N or auto, got {name!r}")
    if not torch.cuda.is_available():
        raise ConfigError(f"{key} is {name!r}, but torch finds no CUDA device here (torch.cuda.is_available() is "
                          "False); use cpu, or auto (CUDA when present)")
    if device.index is not None and device.index >= torch.cuda.device_count():
        raise ConfigError(f"{key} is {name!r}, but torch sees {torch.cuda.device_count()} CUDA device(s)")


def validate_physics(plant: PlantConfig, valve: ValveConfig, sim_dt: float) -> None:
    """Plant, valve and step: the checks shared by evaluation and training."""
    check_value("sim.dt", sim_dt, range_of(SimConfig, "dt"))
    check_ranges(plant, "plant.")
    check_ranges(valve, "valve.")
    require(valve.fD <= valve.fS, "valve.fD", f"<= valve.fS = {valve.fS} (kinetic friction "
             "cannot exceed static friction in this model)", valve.fD)
    require(valve.boundary in BOUNDARIES, "valve.boundary", f"one of {list(BOUNDARIES)}", valve.boundary)
    PROCESSES.check(plant.kind)


def validate_noise(noise: NoiseConfig, sim_dt: float) -> None:
    check_ranges(noise, "noise.")
    v = noise.vibration
    if v is not None:
        require(v.f_min_hz <= v.f_max_hz, "noise.vibration.f_min_hz", f"in (0, f_max_hz = {v.f_max_hz}]", v.f_min_hz)
        max_dt = 0.2 / v.f_max_hz
        require(sim_dt <= max_dt + 1e-12, "sim.dt", f"<= {max_dt:g} s so that {v.f_max_hz:g} Hz "
                 "vibration is represented (5 samples a period)", sim_dt)


def validate_reward(reward: RewardConfig) -> None:
    """The reward's numbers (its ``kind`` is checked by ``envs.rewards.REWARDS``)."""
    check_ranges(reward, "reward.")
    require(reward.min_flow < reward.max_flow, "reward.min_flow", f"< reward.max_flow = {reward.max_flow}",
            reward.min_flow)
    require(reward.clip is None or (len(reward.clip) == 2 and reward.clip[0] < reward.clip[1]),
             "reward.clip", "null or [low, high] with low < high", reward.clip)
    for key in ("travel_weight", "reversal_weight", "command_weight"):
        w = getattr(reward, key)
        require(w >= 0 and w < float("inf"), f"reward.{key}", ">= 0 and finite (a wear cost, subtracted)", w)
        # RewardClipping acts on the reward after the wear cost is subtracted: a 0.03 price on a
        # step's 20 % of travel (0.6) vanishes under a [0, 1] clip of a hybrid reward near 0
        require(w == 0 or reward.clip is None, f"reward.{key}",
                "0 with reward.clip set (the clip would cut the wear cost off the reward)", w)
    # A budget prices the travel with a multiplier that rises while the agent overspends; a reward
    # clip would cut the priced reward off at its bounds, so the multiplier could rise without
    # bound and without effect (training.dual)
    require(reward.travel_budget is None or reward.clip is None, "reward.travel_budget",
            "null with reward.clip set (the clip hides the travel cost the budget's multiplier prices)",
            reward.travel_budget)


def validate_env(env: EnvConfig, sim_dt: float, agent_dt: float) -> None:
    check_ranges(env, "env.")
    check_value("agent.dt", agent_dt, range_of(AgentConfig, "dt"))
    check_multiple(agent_dt, sim_dt, "agent.dt")
    require(len(env.obs_loc) == 3 and len(env.obs_scale) == 3, "env.obs_scale",
             "3 positive values (y, e, int e) with 3 obs_loc values", env.obs_scale)
    check_device(env.device, "env.device")


def validate_agent(agent: AgentConfig, exploration: ExplorationConfig) -> None:
    """The agent's and the exploration's numbers (their kinds are checked by their registries)."""
    check_ranges(agent, "agent.")
    check_ranges(exploration, "exploration.")
    require(len(agent.actor.hidden) >= 1, "agent.actor.hidden", "a non-empty list of widths >= 1", agent.actor.hidden)
    cells = agent.critic.state_cells
    require(len(cells) >= 1 and all(int(c) >= 1 for c in cells), "agent.critic.state_cells",
             "a non-empty list of widths >= 1", cells)
    # the two paths are summed: checked here, before any run directory exists (agents.ddpg.TwoPathCritic)
    require(agent.critic.action_cells == cells[-1], "agent.critic.action_cells",
             f"the state path's last width, agent.critic.state_cells[-1] = {cells[-1]} (the paths are summed)",
             agent.critic.action_cells)
    require(isinstance(agent.sampler, dict) and "_target_" in agent.sampler, "agent.sampler",
             "a mapping with a _target_ (a torchrl.data Sampler)", agent.sampler)
    require(agent.batch_size <= agent.buffer_size, "agent.batch_size",
             f"<= agent.buffer_size = {agent.buffer_size} (the buffer must hold a batch)", agent.batch_size)


#: How far the update rate a full collector batch trains at may lie from ``agent.utd`` (see _validate_schedule).
UTD_TOLERANCE = 0.10


def _validate_schedule(cfg: TrainConfig) -> None:
    """Collection and updates: whole batches per episode, and at least one update per batch."""
    a, env = cfg.agent, cfg.env
    require(env.episode_steps % a.collect_steps == 0, "agent.collect_steps",
             f"a divisor of env.episode_steps = {env.episode_steps}", a.collect_steps)
    frames = env.num_envs * a.collect_steps  # the frames of a full collector batch
    require(round(a.utd * frames) >= 1, "agent.utd",
             f"large enough for one update per collector batch of {frames} frames (env.num_envs x "
             f"agent.collect_steps): round(agent.utd x {frames}) is 0, so the agent would never learn; "
             f"above {0.5 / frames:.3g}", a.utd)
    # A batch does round(utd x its stored frames) updates (training.stage), so a full batch trains at
    # round(utd x F) / F updates per frame: 0.25 x 50 = 12.5 trains at 0.24 (a rounding), but 0.6 on
    # one env and one step would train at 1.0, silently. Refused where the rate trained is more than
    # UTD_TOLERANCE off the one asked for. (A batch short of frames, after a termination or in a stage's
    # last, smaller round, rounds its own product.)
    per_batch = a.utd * frames
    whole = round(per_batch)
    off = abs(whole - per_batch) / per_batch
    near = sorted({max(1, math.floor(per_batch)), math.ceil(per_batch)})
    require(off <= UTD_TOLERANCE, "agent.utd",
             f"within {UTD_TOLERANCE:.0%} of the rate a full collector batch of {frames} frames trains at (env.num_envs "
             f"x agent.collect_steps; a batch does round(agent.utd x its frames) updates): agent.utd x {frames} = "
             f"{per_batch:.6g} rounds to {whole}, {whole / frames:.6g} updates per frame, {off:.0%} off; e.g. "
             + " or ".join(f"{k / frames:.6g}" for k in near), a.utd)


def _validate_validation_step(cfg: TrainConfig) -> None:
    """The fixed validation scenario each stage runs (``training.stage._validation``)."""
    t = cfg.train
    check_multiple(t.validation_duration, cfg.sim.dt, "train.validation_duration")
    require(t.validation_r != t.validation_y0, "train.validation_r",
             f"different from train.validation_y0 = {t.validation_y0} (the validation is a step)", t.validation_r)


def validate_train(cfg: TrainConfig, *, physics: bool = True) -> None:
    """Every check of a training config that needs no file; raises ``ConfigError`` naming the key.

    ``physics=False`` skips the checks of the plant and the valve together (``valve.fD <= valve.fS``,
    ...): a curriculum's run-level config holds the composed ``grade=``, which no stage trains on,
    and each stage's own config is checked with its grade (``training.curriculum.plan_stages``).
    """
    check_numbers(cfg)  # every numeric key, against config.ranges
    if physics:
        validate_physics(cfg.plant, cfg.valve, cfg.sim.dt)
    validate_noise(cfg.noise, cfg.sim.dt)
    validate_reward(cfg.reward)
    validate_env(cfg.env, cfg.sim.dt, cfg.agent.dt)
    validate_agent(cfg.agent, cfg.exploration)
    validate_algo(cfg.algo, cfg.agent)
    _validate_schedule(cfg)
    _validate_validation_step(cfg)
    t = cfg.train
    # first_above stops at keep_stop_at: below keep_at a stage could stop before it kept an agent
    require(t.keep != "first_above" or t.keep_stop_at is None or t.keep_stop_at >= t.keep_at,
            "train.keep_stop_at", f">= train.keep_at = {t.keep_at:g} (or null) under train.keep=first_above",
            t.keep_stop_at)
    check_device(cfg.sim.device, "sim.device")
    stages = cfg.curriculum.stages
    if stages is not None and len(stages) == 0:
        raise ConfigError("curriculum.stages must hold at least one stage, got an empty list")


def validate_controller(ctrl, sim_dt: float, key: str = "controller", valve_clip: bool = True) -> None:
    """A typed controller option (``controllers.controller_config``): its numbers and output limits.

    ``key`` names it in errors: ``controller`` for the composed option, or e.g.
    ``controllers[capaci]`` for another option of ``controllers=[...]``.
    """
    check_ranges(ctrl, f"{key}.")
    if valve_clip and isinstance(ctrl, OpenLoopConfig):  # the author's unclipped valve takes any command
        require(0 <= ctrl.u <= 100, f"{key}.u", "in [0, 100] (% open; valve.clip=false admits any)", ctrl.u)
    if getattr(ctrl, "saturate", False):
        require(ctrl.u_min < ctrl.u_max, f"{key}.u_min", f"< {key}.u_max = {ctrl.u_max} %", ctrl.u_min)
    dt = getattr(ctrl, "dt", None)
    if dt is not None:
        check_multiple(dt, sim_dt, f"{key}.dt")


def validate_evaluate(cfg: EvaluateConfig, controllers=None) -> None:
    """Every check of an evaluation config (and its controllers); ``ConfigError`` naming the key.

    ``controllers`` maps each controller to run to its typed config (``EvaluationCase.controllers``);
    the composed option is named ``controller``, the others ``controllers[<name>]``.
    """
    check_numbers(cfg)  # every numeric key, against config.ranges
    validate_physics(cfg.plant, cfg.valve, cfg.sim.dt)
    validate_noise(cfg.noise, cfg.sim.dt)
    check_multiple(cfg.sim.duration, cfg.sim.dt, "sim.duration")
    if cfg.sim.trace_dt is not None:
        check_multiple(cfg.sim.trace_dt, cfg.sim.dt, "sim.trace_dt")
    check_device(cfg.sim.device, "sim.device")
    require(cfg.reference.kind in Waveform.KINDS, "reference.kind", f"one of {list(Waveform.KINDS)}",
            cfg.reference.kind)
    for i, zoom in enumerate(cfg.zooms):
        require(len(zoom) == 2 and zoom[0] < zoom[1], f"zooms[{i}]", "[t0, t1] with t0 < t1 (s)", zoom)
    composed = getattr(cfg.controller, "name", None)
    for name, ctrl in (controllers or {}).items():
        validate_controller(ctrl, cfg.sim.dt, "controller" if name == composed else f"controllers[{name}]",
                            valve_clip=cfg.valve.clip)


def validate_algo(algo: AlgoConfig, agent: AgentConfig) -> None:
    """The algorithm's numbers (``algo.*``; its name is checked by ``agents.builder.ALGORITHMS``) and CAPS's."""
    caps = agent.caps
    for key in ("lambda_t", "lambda_s", "sigma_s"):
        require(getattr(caps, key) >= 0, f"agent.caps.{key}", ">= 0", getattr(caps, key))
    require(caps.lambda_s == 0 or caps.sigma_s > 0, "agent.caps.sigma_s",
             f"> 0 when agent.caps.lambda_s = {caps.lambda_s} > 0 (the spatial term needs a perturbation)", caps.sigma_s)
    if hasattr(algo, "loss_function"):
        require(algo.loss_function in ("l2", "l1", "smooth_l1"), "algo.loss_function", "l2, l1 or smooth_l1",
                algo.loss_function)
    if hasattr(algo, "policy_delay"):  # TD3
        require(algo.policy_delay >= 1, "algo.policy_delay", ">= 1 update", algo.policy_delay)
        require(algo.policy_noise >= 0, "algo.policy_noise", ">= 0 (action units)", algo.policy_noise)
        require(algo.noise_clip >= 0, "algo.noise_clip", ">= 0 (action units)", algo.noise_clip)
    if hasattr(algo, "alpha_init"):  # SAC
        require(algo.alpha_init > 0, "algo.alpha_init", "> 0", algo.alpha_init)
        require(algo.lr_alpha > 0, "algo.lr_alpha", "> 0", algo.lr_alpha)
