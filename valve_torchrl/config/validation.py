"""Range checks of typed configs, with errors that name the key and its allowed range.

These are the checks that need no file and no registry above the plant: numbers, shapes and the
plant's own kinds. A key whose values map to code (``reward.kind``, ``exploration.kind``,
``logger.kind``, ``agent.algo``, ``controller.kind``) is checked by that code's registry, which
holds the one list of options (``valve_torchrl.registry``); ``training.curriculum.run_training``
and ``evaluation.run_evaluation`` call those checks before anything runs.
"""

from __future__ import annotations

import math

from valve_torchrl.config.schemas import (
    AgentConfig,
    EnvConfig,
    EvaluateConfig,
    ExplorationConfig,
    NoiseConfig,
    PlantConfig,
    RewardConfig,
    TrainConfig,
    ValveConfig,
)
from valve_torchrl.plant.loop import steps_per
from valve_torchrl.plant.process import PROCESSES
from valve_torchrl.plant.signals import Waveform
from valve_torchrl.plant.valve import BOUNDARIES
from valve_torchrl.registry import ConfigError

__all__ = [
    "check_multiple",
    "require",
    "validate_agent",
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
    except ValueError as err:
        raise ConfigError(str(err)) from None


def validate_physics(plant: PlantConfig, valve: ValveConfig, sim_dt: float) -> None:
    """Plant, valve and step: the checks shared by evaluation and training."""
    require(sim_dt > 0, "sim.dt", "> 0 s", sim_dt)
    require(plant.k > 0, "plant.k", "> 0 (flow per % open)", plant.k)
    require(plant.T > 0, "plant.T", "> 0 s", plant.T)
    require(plant.L >= 0, "plant.L", ">= 0 s", plant.L)
    require(valve.fS >= 0, "valve.fS", ">= 0 (% of travel)", valve.fS)
    require(valve.fD >= 0, "valve.fD", ">= 0 (% of travel)", valve.fD)
    require(valve.fD <= valve.fS, "valve.fD", f"<= valve.fS = {valve.fS} (kinetic friction "
             "cannot exceed static friction in this model)", valve.fD)
    require(valve.boundary in BOUNDARIES, "valve.boundary", f"one of {list(BOUNDARIES)}", valve.boundary)
    PROCESSES.check(plant.kind)


def validate_noise(noise: NoiseConfig, sim_dt: float) -> None:
    for where in ("reference", "plant_input", "plant_output"):
        g = getattr(noise, where)
        if g is None:
            continue
        require(g.sigma >= 0, f"noise.{where}.sigma", ">= 0", g.sigma)
        require(g.rate_hz is None or g.rate_hz > 0, f"noise.{where}.rate_hz", "> 0 Hz or null", g.rate_hz)
    v = noise.vibration
    if v is not None:
        require(0 < v.f_min_hz <= v.f_max_hz, "noise.vibration.f_min_hz", f"in (0, f_max_hz = {v.f_max_hz}]", v.f_min_hz)
        max_dt = 0.2 / v.f_max_hz
        require(sim_dt <= max_dt + 1e-12, "sim.dt", f"<= {max_dt:g} s so that {v.f_max_hz:g} Hz "
                 "vibration is represented (5 samples a period)", sim_dt)


def validate_reward(reward: RewardConfig) -> None:
    """The reward's numbers (its ``kind`` is checked by ``envs.rewards.REWARDS``)."""
    require(reward.delta > 0, "reward.delta", "> 0", reward.delta)
    require(reward.lam > 0, "reward.lam", "> 0", reward.lam)
    require(reward.e_scale > 0, "reward.e_scale", "> 0", reward.e_scale)
    require(reward.max_flow > 0, "reward.max_flow", "> 0", reward.max_flow)
    require(reward.min_flow < reward.max_flow, "reward.min_flow", f"< reward.max_flow = {reward.max_flow}",
            reward.min_flow)
    require(reward.scale > 0, "reward.scale", "> 0", reward.scale)
    require(reward.clip is None or (len(reward.clip) == 2 and reward.clip[0] < reward.clip[1]),
             "reward.clip", "null or [low, high] with low < high", reward.clip)
    for key in ("travel_weight", "reversal_weight", "command_weight"):
        w = getattr(reward, key)
        require(w >= 0 and w < float("inf"), f"reward.{key}", ">= 0 and finite (a wear cost, subtracted)", w)


def validate_env(env: EnvConfig, sim_dt: float, agent_dt: float) -> None:
    check_multiple(agent_dt, sim_dt, "agent.dt")
    require(env.num_envs >= 1, "env.num_envs", ">= 1", env.num_envs)
    require(env.episode_steps >= 1, "env.episode_steps", ">= 1", env.episode_steps)
    require(env.reference_high >= 1, "env.reference_high", ">= 1", env.reference_high)
    require(len(env.obs_loc) == 3 and len(env.obs_scale) == 3 and min(env.obs_scale) > 0,
             "env.obs_scale", "3 positive values (y, e, int e) with 3 obs_loc values", env.obs_scale)


def validate_agent(agent: AgentConfig, exploration: ExplorationConfig) -> None:
    """The agent's and the exploration's numbers (their kinds are checked by their registries)."""
    require(0 <= agent.gamma < 1, "agent.gamma", "in [0, 1)", agent.gamma)
    require(0 < agent.tau <= 1, "agent.tau", "in (0, 1]", agent.tau)
    for key in ("batch_size", "buffer_size"):
        require(getattr(agent, key) >= 1, f"agent.{key}", ">= 1", getattr(agent, key))
    for key in ("lr_actor", "lr_critic", "grad_clip", "utd"):
        require(getattr(agent, key) > 0, f"agent.{key}", "> 0", getattr(agent, key))
    require(agent.warmup_frames >= 0, "agent.warmup_frames", ">= 0", agent.warmup_frames)
    require(agent.collect_steps >= 1, "agent.collect_steps", ">= 1", agent.collect_steps)
    require(len(agent.actor.hidden) >= 1 and min(agent.actor.hidden) >= 1, "agent.actor.hidden",
             "a non-empty list of widths >= 1", agent.actor.hidden)
    require(isinstance(agent.sampler, dict) and "_target_" in agent.sampler, "agent.sampler",
             "a mapping with a _target_ (a torchrl.data Sampler)", agent.sampler)
    require(exploration.sigma_pct >= 0, "exploration.sigma_pct", ">= 0 (% of travel)", exploration.sigma_pct)
    require(0 <= exploration.decay < 1, "exploration.decay", "in [0, 1)", exploration.decay)
    require(exploration.theta >= 0, "exploration.theta", ">= 0", exploration.theta)


def validate_train(cfg: TrainConfig) -> None:
    """Every range check of a training config; raises ``ConfigError``."""
    validate_physics(cfg.plant, cfg.valve, cfg.sim.dt)
    validate_noise(cfg.noise, cfg.sim.dt)
    validate_reward(cfg.reward)
    validate_env(cfg.env, cfg.sim.dt, cfg.agent.dt)
    validate_agent(cfg.agent, cfg.exploration)
    require(cfg.env.episode_steps % cfg.agent.collect_steps == 0, "agent.collect_steps",
             f"a divisor of env.episode_steps = {cfg.env.episode_steps}", cfg.agent.collect_steps)
    t = cfg.train
    require(t.episodes is None or t.episodes >= 1, "train.episodes", ">= 1 or null", t.episodes)
    require(t.checkpoint_every >= 1, "train.checkpoint_every", ">= 1 episode", t.checkpoint_every)
    require(t.validate_every >= 1, "train.validate_every", ">= 1 episode", t.validate_every)
    require(cfg.curriculum.budget_scale > 0, "curriculum.budget_scale", "> 0", cfg.curriculum.budget_scale)
    require(cfg.curriculum.promote_window >= 1, "curriculum.promote_window", ">= 1", cfg.curriculum.promote_window)
    require(t.keep_window >= 1, "train.keep_window", ">= 1 episode", t.keep_window)
    require(math.isfinite(t.keep_at), "train.keep_at", "a finite return", t.keep_at)
    require(t.keep_stop_at is None or math.isfinite(t.keep_stop_at), "train.keep_stop_at", "a finite return or null",
            t.keep_stop_at)
    stages = cfg.curriculum.stages
    if stages is not None:
        if len(stages) == 0:
            raise ConfigError("curriculum.stages must hold at least one stage, got an empty list")
        for i, st in enumerate(stages):
            require(st.episodes >= 1, f"curriculum.stages[{i}].episodes", ">= 1", st.episodes)


def validate_evaluate(cfg: EvaluateConfig) -> None:
    """Every range check of an evaluation config; raises ``ConfigError`` naming the key."""
    validate_physics(cfg.plant, cfg.valve, cfg.sim.dt)
    validate_noise(cfg.noise, cfg.sim.dt)
    require(cfg.sim.duration > 0, "sim.duration", "> 0 s", cfg.sim.duration)
    check_multiple(cfg.sim.duration, cfg.sim.dt, "sim.duration")
    if cfg.sim.trace_dt is not None:
        check_multiple(cfg.sim.trace_dt, cfg.sim.dt, "sim.trace_dt")
    require(cfg.sim.y0 is None or cfg.sim.y0 >= 0, "sim.y0", ">= 0 or null", cfg.sim.y0)
    require(cfg.sim.segment_steps >= 1, "sim.segment_steps", ">= 1", cfg.sim.segment_steps)
    require(cfg.reference.kind in Waveform.KINDS, "reference.kind", f"one of {list(Waveform.KINDS)}",
            cfg.reference.kind)
