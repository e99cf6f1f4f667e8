"""Reward families of the paper (SPEC section 2), as pure functions of the observed flow and error.

Scaling (x0.01 ... x100) and clipping are not here: they are TorchRL transforms chosen by config
(``envs.transforms.make_env``).
"""

from __future__ import annotations

import torch

from valve_torchrl.config import RewardConfig

__all__ = ["REWARD_KINDS", "reward"]

REWARD_KINDS = ("discrete", "continuous", "hybrid")


def reward(cfg: RewardConfig, y: torch.Tensor, e: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Reward and out-of-range flag for flow ``y`` and error ``e`` (same shape, flow units).

    Returns
    -------
    r : torch.Tensor
        ``discrete``: 10 if ``|e| < delta`` else -1; ``hybrid``: ``1 / (|e| + lam)``;
        ``continuous``: ``-|e| / e_scale``; ``penalty`` wherever the flow is out of range.
    out_of_range : torch.Tensor
        ``y <= 0`` or ``y > max_flow`` (bool): the episode terminates.
    """
    ae = e.abs()
    if cfg.kind == "discrete":
        r = torch.where(ae < cfg.delta, 10.0, -1.0).to(e.dtype)
    elif cfg.kind == "hybrid":
        r = 1.0 / (ae + cfg.lam)
    elif cfg.kind == "continuous":
        r = -ae / cfg.e_scale
    else:
        raise ValueError(f"reward.kind must be one of {REWARD_KINDS}, got {cfg.kind!r}")
    out = (y <= 0) | (y > cfg.max_flow)
    return torch.where(out, cfg.penalty, r), out
