"""SAC (Haarnoja et al. 2018, the v2 form without a value network) from TorchRL parts.

- Actor: a ``ProbabilisticActor`` whose body is the ``agent.actor`` MLP (the paper's FC(3) tanh
  by default) with two outputs per action, split by ``NormalParamExtractor`` into ``loc`` and a
  positive ``scale`` (TorchRL's ``biased_softplus_1.0``, floor 1e-4), and a ``TanhNormal``
  bounded to the action spec. It samples while collecting (its own exploration) and its
  deterministic mode, ``tanh(loc)`` mapped to the bounds, is what ``policy.pt`` exports and the
  validation runs (``agents.export``);
- two critics of the paper's two-path shape, each initialised on its own, with soft targets;
- ``SACLoss``: the actor minimises ``alpha log pi(a|s) - min_i Q_i(s, a)``, ``a`` reparameterised;
  the critics regress on ``r + gamma (1 - terminated) (min_i Q'_i(s', a') - alpha log pi(a'|s'))``;
  with ``fixed_alpha=false`` the temperature is tuned so that the policy's entropy approaches
  ``target_entropy`` (``-dim(action)`` by default), by Adam on ``log alpha`` at ``lr_alpha``.

N agents stacked (``agents.stacking``, ``train.agents=N``) train on :class:`StackedSACLoss`: the
same loss with one ``log alpha`` per agent, and an actor whose ``TanhNormal`` reparameterises
with given standard-normal draws (:class:`GivenNoiseTanhNormal`, ``SAC_NOISE_KEY`` of the batch
for the actor's action and of its ``"next"`` for the target's), which each agent draws from its
own stream before the loss runs, where ``SACLoss`` draws them from the global RNG.
"""

from __future__ import annotations

from functools import partial

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torch.distributions.utils import _sum_rightmost
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators
from torchrl.objectives.sac import compute_rsample_log_prob

from valve_torchrl.agents.ddpg import _activation
from valve_torchrl.agents.fast_path import FusedSoftUpdate

__all__ = ["SAC_NOISE_KEY", "SCALE_LB", "SCALE_MAPPING", "GivenNoiseTanhNormal", "StackedSACLoss", "make_sac_actor",
           "make_sac_loss", "stacked_sac_actor"]

#: The batch entry (and the batch's ``"next"`` entry) holding the ``N(0, 1)`` draw that the stacked
#: actor's ``TanhNormal`` reparameterises (``GivenNoiseTanhNormal``).
SAC_NOISE_KEY = "sac_action_noise"

#: The scale head: TorchRL's defaults for ``NormalParamExtractor`` (fixed, so not in the signature).
SCALE_MAPPING, SCALE_LB = "biased_softplus_1.0", 1e-4


def make_sac_actor(action_spec: TensorSpec, hidden: list[int], activation: str, obs_dim: int) -> ProbabilisticActor:
    """``observation -> (loc, scale) -> TanhNormal -> action`` within the spec's bounds.

    Parameters
    ----------
    action_spec : TensorSpec
        Bounded action spec, shape ``(act_dim,)``.
    hidden : list of int
        Hidden widths of the body; ``activation`` its hidden activation (``tanh`` | ``relu`` | ``elu``).
    obs_dim : int
        Width of the observation.
    """
    act_dim = action_spec.shape[-1]
    body = nn.Sequential(
        MLP(in_features=obs_dim, out_features=2 * act_dim, num_cells=list(hidden),
            activation_class=_activation(activation)),
        NormalParamExtractor(scale_mapping=SCALE_MAPPING, scale_lb=SCALE_LB),
    )
    module = TensorDictModule(body, in_keys=["observation"], out_keys=["loc", "scale"])
    return _probabilistic(module, action_spec)


def _probabilistic(module: TensorDictModule, action_spec: TensorSpec, given_noise: bool = False) -> ProbabilisticActor:
    in_keys = {"loc": "loc", "scale": "scale", "noise": SAC_NOISE_KEY} if given_noise else ["loc", "scale"]
    return ProbabilisticActor(module, in_keys=in_keys, spec=action_spec,
                              distribution_class=GivenNoiseTanhNormal if given_noise else TanhNormal,
                              distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high,
                                                   "tanh_loc": False},
                              default_interaction_type=ExplorationType.RANDOM)


def stacked_sac_actor(actor: ProbabilisticActor, action_spec: TensorSpec) -> ProbabilisticActor:
    """``actor``'s body (its parameters shared) behind a ``GivenNoiseTanhNormal``: the stacked loss's actor."""
    return _probabilistic(actor.module[0], action_spec, given_noise=True)


def make_sac_loss(actor, critics: list, action_spec, gamma: float, tau: float, *, alpha_init: float,
                  fixed_alpha: bool, target_entropy: float | None, loss_function: str = "l2",
                  fast_path: bool = True, reduction: str = "mean",
                  n_agents: int | None = None) -> tuple[SACLoss, SoftUpdate]:
    """``SACLoss`` (v2) with one Q network per module of ``critics``, and its soft target update.

    ``target_entropy=None`` is TorchRL's ``"auto"``, ``-dim(action)``. ``n_agents``: a
    :class:`StackedSACLoss` of that many agents (``actor`` a :func:`stacked_sac_actor`).
    """
    kind = SACLoss if n_agents is None else partial(StackedSACLoss, n_agents=n_agents)
    loss = kind(actor, list(critics), num_qvalue_nets=len(critics), loss_function=loss_function,
                alpha_init=alpha_init, fixed_alpha=fixed_alpha,
                target_entropy="auto" if target_entropy is None else float(target_entropy),
                action_spec=action_spec, delay_actor=False, delay_qvalue=True, reduction=reduction,
                **({"scalar_output_mode": "exclude"} if reduction == "none" else {}))  # per-sample: no alpha/entropy
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    _ = loss.target_entropy  # TorchRL registers it as a buffer on first use: here, so the state dict is whole
    return loss, (FusedSoftUpdate if fast_path else SoftUpdate)(loss, tau=tau)


# --- fenced deviation: TorchRL's TanhNormal and SACLoss with the draws given, one alpha per agent ----
class GivenNoiseTanhNormal(TanhNormal):
    """``TanhNormal`` reparameterised with a given ``N(0, 1)`` draw ``noise`` (shape of ``loc``).

    ``rsample_and_log_prob`` (what ``SACLoss`` calls) is TorchRL 0.15.0's, with the base Normal's
    ``rsample`` (``loc + eps * scale``, ``eps`` drawn by ``torch.distributions``) on ``noise``
    instead of a fresh draw: N stacked agents draw each its own from its own stream.
    """

    def __init__(self, loc, scale, noise, **kwargs):
        super().__init__(loc, scale, **kwargs)
        self.noise = noise

    def rsample_and_log_prob(self, sample_shape=()):
        if tuple(sample_shape):
            raise ValueError("GivenNoiseTanhNormal draws one sample (its given noise)")
        root = self.root_dist
        preimage = root.loc + self.noise * root.scale  # torch.distributions.Normal.rsample, eps given
        transform = self.transforms[0]
        sample = transform(preimage)
        log_prob = self.base_dist.log_prob(preimage) - _sum_rightmost(
            transform.log_abs_det_jacobian(preimage, sample), len(self.event_shape))
        return sample, log_prob


class StackedSACLoss(SACLoss):
    """``SACLoss`` of N stacked agents: one ``log alpha`` per agent, ``(N,)``, broadcast over each
    agent's ``(B,)`` batch, and its actor a :func:`stacked_sac_actor` (the draws given).

    ``SACLoss`` holds one scalar ``log_alpha`` and uses it as a scalar in three places; here
    ``_alpha`` is ``(N, 1)``, ``_alpha_loss`` and ``_compute_target_v2`` (TorchRL 0.15.0's, the
    ``skip_done_states=False`` branch, MIT licence, Meta Platforms) broadcast it per agent:
    the same elementwise products on each agent's entries. ``tests/unit/test_stacking.py``
    checks each against ``SACLoss`` on the draw that ``SACLoss`` itself makes.
    """

    def __init__(self, *args, n_agents: int, **kwargs):
        super().__init__(*args, **kwargs)
        if self.skip_done_states:
            raise ValueError("StackedSACLoss: skip_done_states is not stacked")
        with torch.no_grad():
            self.log_alpha.data = self.log_alpha.data.expand(n_agents).clone()

    @property
    def _alpha(self):
        if self.min_log_alpha is not None or self.max_log_alpha is not None:
            self.log_alpha.data.clamp_(self.min_log_alpha, self.max_log_alpha)
        with torch.no_grad():
            alpha = self.log_alpha.exp()
        return alpha.unsqueeze(-1)  # (N, 1): each agent's, over its batch

    def _alpha_loss(self, log_prob: torch.Tensor) -> torch.Tensor:
        if self.target_entropy is not None:
            return -self.log_alpha.unsqueeze(-1) * (log_prob + self.target_entropy)
        return torch.zeros_like(log_prob)

    def _compute_target_v2(self, tensordict) -> torch.Tensor:
        tensordict = tensordict.clone(False)
        with torch.no_grad():
            with set_exploration_type(ExplorationType.RANDOM), self.actor_network_params.to_module(
                    self.actor_network, preserve_module_state=False):
                next_tensordict = tensordict.get("next").copy()
                next_dist = self.actor_network.get_dist(next_tensordict)
                next_action, next_sample_log_prob = compute_rsample_log_prob(next_dist)
                next_tensordict.set(self.tensor_keys.action, next_action)
            next_tensordict_expand = self._vmap_qnetworkN0(next_tensordict, self.target_qvalue_network_params)
            state_action_value = next_tensordict_expand.get(self.tensor_keys.state_action_value)
            if state_action_value.shape[-len(next_sample_log_prob.shape):] != next_sample_log_prob.shape:
                next_sample_log_prob = next_sample_log_prob.unsqueeze(-1)
            # (N, 1, 1): each agent's alpha over its (B, 1) log-probabilities (TorchRL: a scalar)
            next_state_value = state_action_value - self._alpha.unsqueeze(-1) * next_sample_log_prob
            next_state_value = next_state_value.min(0)[0]
            tensordict.set(("next", self.value_estimator.tensor_keys.value), next_state_value)
            return self.value_estimator.value_estimate(tensordict).squeeze(-1)
# --- end of the fenced deviation ---------------------------------------------------------------------
