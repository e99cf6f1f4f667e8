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

N agents stacked (``agents.stacking``, ``train.agents=N``) train on :class:`StackedTD3Loss`: the
same loss, with each agent's target smoothing noise drawn from that agent's own stream before
the loss runs and read from the batch (``TARGET_NOISE_KEY``), where ``TD3Loss.value_loss`` draws
one ``randn_like`` for the whole batch from the global RNG.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs.utils import step_mdp
from torchrl.objectives import SoftUpdate, TD3Loss, ValueEstimators
from torchrl.objectives.utils import distance_loss

from valve_torchrl.agents.fast_path import FusedSoftUpdate

__all__ = ["TARGET_NOISE_KEY", "StackedTD3Loss", "make_td3_loss"]

#: The batch entry holding the standard-normal draw of the target smoothing noise (StackedTD3Loss).
TARGET_NOISE_KEY = "target_action_noise"


def make_td3_loss(actor, critics: list, action_spec, gamma: float, tau: float, *, policy_noise: float,
                  noise_clip: float, loss_function: str = "l2", fast_path: bool = True, reduction: str = "mean",
                  stacked: bool = False) -> tuple[TD3Loss, SoftUpdate]:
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
    reduction : str
        The loss's (``none``: per-sample losses, which N stacked agents reduce per agent).
    stacked : bool
        A :class:`StackedTD3Loss` (the smoothing noise given in the batch), for stacked agents.
    """
    if isinstance(action_spec, Unbounded):  # the identity map without the valve's clip: nothing to clamp a' to
        shape = tuple(action_spec.shape)
        bound = {"bounds": (torch.full(shape, -math.inf), torch.full(shape, math.inf))}
    else:
        bound = {"action_spec": action_spec}
    loss = (StackedTD3Loss if stacked else TD3Loss)(actor, list(critics), **bound, reduction=reduction, num_qvalue_nets=len(critics),
                   policy_noise=policy_noise, noise_clip=noise_clip, loss_function=loss_function,
                   delay_actor=True, delay_qvalue=True)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss, (FusedSoftUpdate if fast_path else SoftUpdate)(loss, tau=tau)


# --- fenced deviation: TorchRL's TD3Loss.value_loss with the smoothing noise given ----------------
class StackedTD3Loss(TD3Loss):
    """``TD3Loss`` whose target smoothing noise is given: ``batch[TARGET_NOISE_KEY]``, ``N(0, 1)``.

    ``TD3Loss.value_loss`` draws ``torch.randn_like(action)`` from the global RNG, one tensor for
    the whole batch, and TorchRL offers no way to pass the noise in. N stacked agents need each
    agent's draw from its own stream, exactly as its separate run draws it (``agents.stacking``
    draws it, agent by agent, before the loss runs). So ``value_loss`` below is TorchRL 0.15.0's
    (MIT licence, Meta Platforms) with that one line changed; the rest (scaling by
    ``policy_noise``, clipping at ``noise_clip``, the clipped double-Q target) is unchanged, and
    ``tests/unit/test_stacking.py`` checks it against ``TD3Loss.value_loss`` on the draw that
    ``TD3Loss`` itself makes (a TorchRL upgrade that changes the body fails there).
    """

    def value_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        weights = self._maybe_get_priority_weight(tensordict)
        tensordict = tensordict.clone(False)
        # The one change: the noise is the batch's, drawn per agent (TorchRL: torch.randn_like(act))
        noise = (tensordict.get(TARGET_NOISE_KEY) * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
        with torch.no_grad():
            next_td_actor = step_mdp(tensordict).select(*self.actor_network.in_keys, strict=False)
            with self.target_actor_network_params.to_module(self.actor_network, preserve_module_state=False):
                next_td_actor = self.actor_network(next_td_actor)
            next_action = (next_td_actor.get(self.tensor_keys.action) + noise).clamp(self.min_action, self.max_action)
            next_td_actor.set(self.tensor_keys.action, next_action)
            next_val_td = next_td_actor.select(*self.qvalue_network.in_keys, strict=False).expand(
                self.num_qvalue_nets, *next_td_actor.batch_size)
            next_target_q1q2 = self._vmap_qvalue_network00(
                next_val_td, self.target_qvalue_network_params).get(self.tensor_keys.state_action_value).squeeze(-1)
        next_target_qvalue = next_target_q1q2.min(0)[0]
        tensordict.set(("next", self.tensor_keys.state_action_value), next_target_qvalue.unsqueeze(-1))
        qval_td = tensordict.select(*self.qvalue_network.in_keys, strict=False).expand(
            self.num_qvalue_nets, *tensordict.batch_size)
        current_qvalue = self._vmap_qvalue_network00(
            qval_td, self.qvalue_network_params).get(self.tensor_keys.state_action_value).squeeze(-1)
        target_value = self.value_estimator.value_estimate(tensordict).squeeze(-1)
        td_error = (current_qvalue - target_value).pow(2)
        loss_qval = distance_loss(current_qvalue, target_value.expand_as(current_qvalue),
                                  loss_function=self.loss_function).sum(0)
        metadata = {"td_error": td_error, "next_state_value": next_target_qvalue.detach(),
                    "pred_value": current_qvalue.detach(), "target_value": target_value.detach()}
        loss_qval = self._reduce_loss(loss_qval, tensordict=tensordict, weights=weights)
        self._clear_weakrefs(tensordict, "actor_network_params", "qvalue_network_params",
                             "target_actor_network_params", "target_qvalue_network_params")
        return loss_qval, metadata
# --- end of the fenced deviation ---------------------------------------------------------------------
