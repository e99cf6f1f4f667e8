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
"""

from __future__ import annotations

from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators

from valve_torchrl.agents.ddpg import _activation
from valve_torchrl.agents.fast_path import FusedSoftUpdate

__all__ = ["SCALE_LB", "SCALE_MAPPING", "make_sac_actor", "make_sac_loss"]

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
    return ProbabilisticActor(module, in_keys=["loc", "scale"], spec=action_spec, distribution_class=TanhNormal,
                              distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high,
                                                   "tanh_loc": False},
                              default_interaction_type=ExplorationType.RANDOM)


def make_sac_loss(actor, critics: list, action_spec, gamma: float, tau: float, *, alpha_init: float,
                  fixed_alpha: bool, target_entropy: float | None, loss_function: str = "l2",
                  fast_path: bool = True) -> tuple[SACLoss, SoftUpdate]:
    """``SACLoss`` (v2) with one Q network per module of ``critics``, and its soft target update.

    ``target_entropy=None`` is TorchRL's ``"auto"``, ``-dim(action)``.
    """
    loss = SACLoss(actor, list(critics), num_qvalue_nets=len(critics), loss_function=loss_function,
                   alpha_init=alpha_init, fixed_alpha=fixed_alpha,
                   target_entropy="auto" if target_entropy is None else float(target_entropy),
                   action_spec=action_spec, delay_actor=False, delay_qvalue=True)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    _ = loss.target_entropy  # TorchRL registers it as a buffer on first use: here, so the state dict is whole
    return loss, (FusedSoftUpdate if fast_path else SoftUpdate)(loss, tau=tau)
