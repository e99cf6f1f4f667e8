"""Reward families of the paper (SPEC section 2), as pure functions of the observed flow and error.

``REWARDS`` is the one registry of families (``reward.kind``): a new family is one registered
function of ``(cfg, |e|)`` here. Scaling (x0.01 ... x100) and clipping are not here: they are
TorchRL transforms chosen by config (``envs.transforms.make_env``).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from valve_torchrl.config import RewardConfig
from valve_torchrl.registry import Registry

__all__ = ["REWARDS", "REWARD_KINDS", "reward"]

#: ``reward.kind`` -> ``f(cfg, |e|)``, the in-range reward (flow units in, reward out).
REWARDS: Registry[Callable[[RewardConfig, torch.Tensor], torch.Tensor]] = Registry("reward.kind")


@REWARDS.register("discrete")
def _discrete(cfg: RewardConfig, ae: torch.Tensor) -> torch.Tensor:
    return torch.where(ae < cfg.delta, 10.0, -1.0).to(ae.dtype)


@REWARDS.register("continuous")
def _continuous(cfg: RewardConfig, ae: torch.Tensor) -> torch.Tensor:
    return -ae / cfg.e_scale


@REWARDS.register("hybrid")
def _hybrid(cfg: RewardConfig, ae: torch.Tensor) -> torch.Tensor:
    return 1.0 / (ae + cfg.lam)


@REWARDS.register("hybrid_max")
def _hybrid_max(cfg: RewardConfig, ae: torch.Tensor) -> torch.Tensor:
    # The author's Compute Rewards subsystem: Switch2 passes |e| where |e| > 0.1, else the
    # constant 0.1, then Reciprocal: 1/max(|e|, lam), also 10 at most.
    return 1.0 / ae.clamp(min=cfg.lam)


REWARD_KINDS = tuple(REWARDS.names())  # kept for callers that read the tuple


def reward(cfg: RewardConfig, y: torch.Tensor, e: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Reward and out-of-range flag for flow ``y`` and error ``e`` (same shape, flow units).

    With ``cfg.deadband = d > 0`` every family reads ``max(|e| - d, 0)`` for ``|e|``: the hybrid
    reward is 10 anywhere in ``|e| <= d``, the discrete one 10 for ``|e| < d + delta``.

    Returns
    -------
    r : torch.Tensor
        ``discrete``: 10 if ``|e| < delta`` else -1; ``hybrid``: ``1 / (|e| + lam)``;
        ``hybrid_max``: ``1 / max(|e|, lam)``; ``continuous``: ``-|e| / e_scale``. Wherever the
        flow is out of range: ``penalty`` (SPEC), or that reward plus ``penalty`` with
        ``penalty_adds`` (the author's ``Add2`` of ``-100 * exceeds_flow``).
    out_of_range : torch.Tensor
        ``y <= min_flow`` (``y < min_flow`` unless ``stop_at_min``) or ``y > max_flow`` (bool):
        the episode terminates. SPEC: ``y <= 0`` or ``y > 200``; the author's Stop-simulation
        subsystem: ``y < 0`` or ``y > 120``.
    """
    ae = e.abs()
    if cfg.deadband:  # the error beyond the dead band (0 inside it); skipped at 0, today's reward bit for bit
        ae = (ae - cfg.deadband).clamp(min=0.0)
    r = REWARDS.get(cfg.kind)(cfg, ae)
    low = (y <= cfg.min_flow) if cfg.stop_at_min else (y < cfg.min_flow)
    out = low | (y > cfg.max_flow)
    return torch.where(out, r + cfg.penalty if cfg.penalty_adds else cfg.penalty, r), out
