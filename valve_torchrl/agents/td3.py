"""TD3 (Fujimoto, van Hoof & Meger 2018) from TorchRL parts: ``TD3Loss`` over the paper's networks.

- the actor of ``agent.actor`` (``agents.ddpg.make_actor``), deterministic, with a target copy;
- two critics of the paper's two-path shape (``agents.ddpg.make_critic``), each built and
  initialised on its own by PyTorch's default initialisation, passed to ``TD3Loss`` as a list
  (TorchRL stacks them and runs them with ``vmap``), with target copies;
- the target: ``y = r + gamma (1 - terminated) min_i Q'_i(s', a')``, ``a' = clip(pi'(s') +
  clip(N(0, policy_noise^2), -noise_clip, noise_clip), low, high)`` (target policy smoothing,
  inside ``TD3Loss.value_loss``), TD(0) at ``agent.gamma``; the actor maximises ``Q_1(s, pi(s))``;
- the **delay is the update loop's** (``agents.builder``: the actor phase runs on every
  ``policy_delay``-th update, then the soft target update), as TorchRL's
  ``sota-implementations/td3`` does it: ``TD3Loss`` itself has no delay.
"""

from __future__ import annotations

import math

import torch
from torchrl.data import Unbounded
from torchrl.objectives import SoftUpdate, TD3Loss, ValueEstimators

from valve_torchrl.agents.fast_path import FusedSoftUpdate

__all__ = ["make_td3_loss"]


def make_td3_loss(actor, critics: list, action_spec, gamma: float, tau: float, *, policy_noise: float,
                  noise_clip: float, loss_function: str = "l2", fast_path: bool = True) -> tuple[TD3Loss, SoftUpdate]:
    """``TD3Loss`` with one Q network per module of ``critics``, and its soft target update at ``tau``.

    Parameters
    ----------
    actor : TensorDictModule
        ``observation -> action``, bounded to ``action_spec``.
    critics : list of ValueOperator
        The Q networks (two for TD3), ``(observation, action) -> state_action_value``, same shape.
    action_spec : TensorSpec
        Bounds of the smoothed target action (``TD3Loss``'s ``bounds=(-inf, inf)`` for an
        ``Unbounded`` spec: the author-code reading's action, which nothing clips).
    policy_noise, noise_clip : float
        Standard deviation and clip of the target smoothing noise, action units.
    fast_path : bool
        ``FusedSoftUpdate`` (one fused lerp) or TorchRL's ``SoftUpdate``.
    """
    if isinstance(action_spec, Unbounded):  # the identity map without the valve's clip: nothing to clamp a' to
        shape = tuple(action_spec.shape)
        bound = {"bounds": (torch.full(shape, -math.inf), torch.full(shape, math.inf))}
    else:
        bound = {"action_spec": action_spec}
    loss = TD3Loss(actor, list(critics), **bound, num_qvalue_nets=len(critics),
                   policy_noise=policy_noise, noise_clip=noise_clip, loss_function=loss_function,
                   delay_actor=True, delay_qvalue=True)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss, (FusedSoftUpdate if fast_path else SoftUpdate)(loss, tau=tau)
