"""``make_env``: the training env as a ``TransformedEnv`` of TorchRL transforms.

- ``ObservationNorm`` with a fixed ``loc``/``scale`` from the physics, not from data: flows and
  references lie in about (21, 101) at reset (centre 60, half-width 40; scale 25 keeps the
  training range within about +-2); errors are within about +-80 (scale 25); the error integral
  of a loop that settles in tens of seconds is a few thousand flow-seconds at most early on, and
  ``Ti = Kp/Ki = 80 s`` for the paper's PID, so 1000 puts it on the error's scale after ~40 s.
  Those are ``env.obs_loc``/``env.obs_scale``; the ``obs=`` kind's further entries extend them
  (``controllers.observation``: a past flow as the flow, a command or a valve position, in the
  travel [0, 100] %, with loc 50 and scale 50).
  ``env.obs_norm=false`` leaves it out: the author's networks take raw observations
  (``imageInputLayer(..., 'Normalization', 'none')``); ``observation_affine`` is then the identity
  (of the kind's width).
- ``StepCounter`` for the 150-step horizon (the env truncates at the same horizon).
- ``InitTracker`` (the OU noise resets with each episode), ``RewardSum`` (the episode return, of
  the unscaled reward, as the paper plots it).
- ``RewardScaling`` (x0.01 ... x100) or ``RewardClipping`` (e.g. to [0, 1]) as configured.
"""

from __future__ import annotations

import torch
from torchrl.envs import (
    Compose,
    InitTracker,
    ObservationNorm,
    RewardClipping,
    RewardScaling,
    RewardSum,
    StepCounter,
    TransformedEnv,
)

from valve_torchrl.config import EnvConfig, RewardConfig
from valve_torchrl.controllers.policy_io import PolicyIO
from valve_torchrl.envs.valve_env import ValveEnv
from valve_torchrl.plant.signals import Disturbances
from valve_torchrl.simulation import resolve_device

__all__ = ["make_env", "observation_affine", "observation_norm"]


def observation_affine(env_cfg: EnvConfig, io: PolicyIO | None = None) -> tuple[list[float], list[float]]:
    """The ``(loc, scale)`` the networks see the observation through: the norm's, or the identity.

    The norm's is ``env.obs_loc``/``env.obs_scale`` extended to the ``obs=`` kind's entries
    (``PolicyIO.norm``; ``io`` defaults to the paper's). What ``policy.pt`` and the checkpoint's
    signature store, and what the training loop reads the normalised error back with.
    """
    io = io or PolicyIO()
    loc, scale = io.norm(env_cfg.obs_loc, env_cfg.obs_scale)  # also checks the 3 base values
    if env_cfg.obs_norm:
        return loc, scale
    return [0.0] * len(loc), [1.0] * len(scale)


def observation_norm(loc, scale) -> ObservationNorm:
    """``(obs - loc) / scale`` on the physical observation (``(y, e, int e)`` and the kind's entries)."""
    return ObservationNorm(
        loc=torch.as_tensor(loc, dtype=torch.float32),
        scale=torch.as_tensor(scale, dtype=torch.float32),
        in_keys=["observation"],
        standard_normal=True,
    )


def make_env(
    env_cfg: EnvConfig,
    reward_cfg: RewardConfig,
    *,
    plant_kind: str,
    k: float,
    T: float,
    L,
    f_s,
    f_d,
    sim_dt: float,
    agent_dt: float,
    disturbances: Disturbances | None = None,
    seed: int | None = None,
    io: PolicyIO | None = None,
    valve_clip: bool = True,
    valve_boundary: str = "stick",
    base_cls: type[ValveEnv] = ValveEnv,
    **base_kwargs,
) -> TransformedEnv:
    """The transformed training env; ``L``, ``f_s``, ``f_d`` may be per env (``num_envs`` values).

    ``env_cfg`` also chooses the reading's switches of the env: ``reset``, ``command_map``,
    ``error_integral`` and ``obs_norm``; ``valve_clip`` and ``valve_boundary`` are ``valve.clip``
    and ``valve.boundary``. ``io`` is the observation kind and action map
    (``controllers.policy_io.policy_io``); the default is the paper's. ``base_cls`` and
    ``base_kwargs``: another ``ValveEnv`` class and its own arguments
    (``envs.agents_env.AgentsValveEnv`` for N agents' envs in one batch).
    """
    io = io or PolicyIO()
    base = base_cls(
        batch_size=(env_cfg.num_envs,),
        L=L, f_s=f_s, f_d=f_d, k=k, T=T, plant_kind=plant_kind,
        sim_dt=sim_dt, agent_dt=agent_dt, episode_steps=env_cfg.episode_steps,
        reward_cfg=reward_cfg, disturbances=disturbances,
        reference_base=env_cfg.reference_base, reference_high=env_cfg.reference_high,
        device=resolve_device(env_cfg.device), seed=seed, io=io, reset=env_cfg.reset, command_map=env_cfg.command_map,
        valve_clip=valve_clip, valve_boundary=valve_boundary, error_integral=env_cfg.error_integral,
        **base_kwargs,
    )
    norm = [observation_norm(*io.norm(env_cfg.obs_loc, env_cfg.obs_scale))] if env_cfg.obs_norm else []
    transforms = [
        *norm,
        StepCounter(max_steps=env_cfg.episode_steps),
        InitTracker(),
        RewardSum(),
    ]
    if reward_cfg.clip is not None:
        transforms.append(RewardClipping(reward_cfg.clip[0], reward_cfg.clip[1]))
    elif reward_cfg.scale != 1.0:
        transforms.append(RewardScaling(loc=0.0, scale=reward_cfg.scale))
    return TransformedEnv(base, Compose(*transforms))
