"""The paper's DDPG agent from TorchRL parts: actor, critic, loss, target updates, exploration.

- Actor ``obs -> FC(3) -> tanh -> FC(1) -> tanh`` (``agent=ddpg_paper``): a ``TensorDictModule``
  MLP ending in TorchRL's ``TanhModule``, which bounds it to the action spec [-1, 1]; or, with
  ``agent.actor.head=linear``, no output nonlinearity (the author's ``FC(3) -> tanh -> FC(1)``).
- Critic: state path ``FC(50) -> ReLU -> FC(25)``, action path ``FC(25)``, summed, ``ReLU ->
  FC(1)`` (the paper's table and the author's code), as a ``ValueOperator``.
- ``DDPGLoss`` with delayed (target) actor and critic and a TD(0) estimator at ``gamma``;
  ``SoftUpdate`` at ``tau`` (its fused form on the fast path, ``agents.fast_path``).
- Ornstein-Uhlenbeck exploration in MATLAB's form (``GeometricOU``).

Factories take explicit arguments; every value comes from the ``agent=``/``exploration=`` YAML.
``ACTOR_HEADS`` (``agent.actor.head``) and ``EXPLORATION`` (``exploration.kind``) are the
registries of their options.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.data import TensorSpec, Unbounded
from torchrl.modules import (
    MLP,
    AdditiveGaussianModule,
    OrnsteinUhlenbeckProcessModule,
    TanhModule,
    ValueOperator,
)
from torchrl.objectives import DDPGLoss, SoftUpdate, ValueEstimators

# Re-exported: the fast paths lived here before they were fenced in agents.fast_path.
from valve_torchrl.agents.fast_path import FusedAdamStep, FusedSoftUpdate, clip_grad_norms_
from valve_torchrl.registry import ConfigError, Registry

__all__ = [
    "ACTOR_HEADS",
    "EXPLORATION",
    "FusedAdamStep",
    "FusedSoftUpdate",
    "GeometricGaussian",
    "GeometricOU",
    "NoExploration",
    "TwoPathCritic",
    "action_span",
    "clip_grad_norms_",
    "make_actor",
    "make_critic",
    "make_exploration",
    "make_loss",
]

_ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}


def _activation(name: str) -> type[nn.Module]:
    if name not in _ACTIVATIONS:
        raise ValueError(f"agent activation must be one of {sorted(_ACTIVATIONS)}, got {name!r}")
    return _ACTIVATIONS[name]


#: ``agent.actor.head`` -> ``f(action_spec) -> module "action_preact" -> "action"``.
ACTOR_HEADS: Registry = Registry("agent.actor.head")


@ACTOR_HEADS.register("tanh")
def _tanh_head(action_spec: TensorSpec) -> TanhModule:
    """The paper's output tanh, scaled to the spec's bounds by TorchRL's ``TanhModule``."""
    if isinstance(action_spec, Unbounded):
        raise ConfigError("agent.actor.head=tanh bounds the action to its spec, but the action spec is Unbounded "
                          "(env.command_map=identity with valve.clip=false); use agent.actor.head=linear, or "
                          "valve.clip=true (spec Bounded(0, 100))")
    return TanhModule(in_keys=["action_preact"], out_keys=["action"], spec=action_spec)


@ACTOR_HEADS.register("linear")
def _linear_head(action_spec: TensorSpec) -> TensorDictModule:
    """No output nonlinearity: the author's actor ends at ``FC(1)``. Under a bounded spec the env
    (and ``policy.pt``) clip the action to it; under an unbounded spec nothing does."""
    return TensorDictModule(nn.Identity(), in_keys=["action_preact"], out_keys=["action"])


def action_span(action_spec: TensorSpec) -> float:
    """Action units that span the valve's 100 % travel: the spec's width, or 100 for an unbounded
    spec, whose action is the command in % itself (``envs.commands``)."""
    if isinstance(action_spec, Unbounded):
        return 100.0
    return float(action_spec.space.high.max() - action_spec.space.low.min())


def make_actor(action_spec: TensorSpec, hidden: list[int], activation: str, obs_dim: int = 3,
               head: str = "tanh") -> TensorDictSequential:
    """Deterministic actor ``observation -> action``: an MLP body and an output head.

    Parameters
    ----------
    action_spec : TensorSpec
        Bounded action spec, shape ``(..., 1)``.
    hidden : list of int
        Hidden widths; ``[3]`` with ``tanh`` is the paper's actor.
    activation : str
        Hidden activation (``tanh`` | ``relu`` | ``elu``).
    head : str
        The output head, a name of ``ACTOR_HEADS`` (``tanh``: bounded to the spec).
    """
    mlp = MLP(in_features=obs_dim, out_features=action_spec.shape[-1], num_cells=list(hidden),
              activation_class=_activation(activation))
    body = TensorDictModule(mlp, in_keys=["observation"], out_keys=["action_preact"])
    return TensorDictSequential(body, ACTOR_HEADS.get(head)(action_spec))


class TwoPathCritic(nn.Module):
    """``Q(s, a) = FC(1)(ReLU(FC_s2(ReLU(FC_s1(s))) + FC_a(a)))`` (the paper's critic).

    Shapes: ``observation (..., obs_dim)``, ``action (..., act_dim)`` -> ``(..., 1)``.
    """

    def __init__(self, obs_dim: int = 3, act_dim: int = 1, state_cells=(50, 25), action_cells: int = 25):
        super().__init__()
        if state_cells[-1] != action_cells:
            raise ValueError(f"agent.critic: the paths are summed, so the state path's last width "
                             f"({state_cells[-1]}) must equal action_cells ({action_cells})")
        self.state_path = MLP(in_features=obs_dim, out_features=state_cells[-1], num_cells=list(state_cells[:-1]),
                              activation_class=nn.ReLU)
        self.action_path = nn.Linear(act_dim, action_cells)
        self.head = nn.Sequential(nn.ReLU(), nn.Linear(action_cells, 1))

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.head(self.state_path(observation) + self.action_path(action))


def make_critic(state_cells: list[int], action_cells: int, obs_dim: int = 3, act_dim: int = 1) -> ValueOperator:
    """Critic ``(observation, action) -> state_action_value``."""
    return ValueOperator(TwoPathCritic(obs_dim, act_dim, tuple(state_cells), action_cells),
                         in_keys=["observation", "action"])


def make_loss(actor, critic, gamma: float, tau: float, fast_path: bool = True,
              reduction: str = "mean") -> tuple[DDPGLoss, SoftUpdate]:
    """``DDPGLoss`` (target actor and critic, TD(0) at ``gamma``) and its soft target update.

    ``fast_path``: ``FusedSoftUpdate`` (one fused lerp), else TorchRL's own ``SoftUpdate``.
    ``reduction``: the loss's (``none``: per-sample losses, which N stacked agents reduce per agent).
    """
    loss = DDPGLoss(actor, critic, loss_function="l2", delay_actor=True, delay_value=True, reduction=reduction)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss, (FusedSoftUpdate if fast_path else SoftUpdate)(loss, tau=tau)


class _GeometricDecay:
    """``step(frames)`` sets the noise multiplier to ``(1 - decay)^k`` after ``k`` agent steps.

    TorchRL's exploration modules anneal linearly; MATLAB decays the noise scale geometrically,
    ``sigma_{k+1} = sigma_k (1 - decay)``, once per agent step. The multiplier is recomputed from
    the step count ``decay_steps`` (a buffer, so it is checkpointed), not multiplied in place, so
    it stays exact after millions of steps instead of accumulating float32 rounding.
    """

    decay: float
    _scale_name = "eps"  # the buffer that scales the added noise

    def _init_decay(self, decay: float) -> None:
        self.decay = float(decay)
        self.register_buffer("decay_steps", torch.zeros((), dtype=torch.int64))

    @property
    def noise_scale(self) -> torch.Tensor:
        """Current multiplier of the initial noise scale, ``(1 - decay)^k``."""
        return getattr(self, self._scale_name)

    def step(self, frames: int = 1) -> None:
        self.decay_steps += int(frames)
        self.noise_scale.data.fill_((1.0 - self.decay) ** int(self.decay_steps))

    def half_life(self) -> float:
        """Steps for the noise scale to halve, ``ln 0.5 / ln(1 - decay)``."""
        return math.log(0.5) / math.log1p(-self.decay) if self.decay > 0 else math.inf


class GeometricOU(_GeometricDecay, OrnsteinUhlenbeckProcessModule):
    """Ornstein-Uhlenbeck noise in MATLAB's form on TorchRL's module.

    ``n_{k+1} = n_k + theta (mu - n_k) Ts + sigma_0 sqrt(Ts) N(0, 1)`` with the added noise scaled
    by ``eps_k = (1 - decay)^k``, so the effective ``sigma_k = sigma_0 (1 - decay)^k`` (the OU
    state's own sigma is constant: TorchRL's internal linear sigma annealing is off).
    """

    def __init__(self, spec, sigma: float, theta: float, dt: float, decay: float, mu: float = 0.0):
        super().__init__(spec, eps_init=1.0, eps_end=0.0, annealing_num_steps=1, theta=theta, mu=mu,
                         sigma=sigma, dt=dt, sigma_min=None)
        self._init_decay(decay)


class GeometricGaussian(_GeometricDecay, AdditiveGaussianModule):
    """Additive Gaussian noise ``sigma_0 (1 - decay)^k N(0, 1)`` (``exploration=gaussian``)."""

    _scale_name = "sigma"  # AdditiveGaussianModule scales its N(mean, std) draw by ``sigma``

    def __init__(self, spec, sigma: float, decay: float):
        super().__init__(spec, sigma_init=1.0, sigma_end=0.0, annealing_num_steps=1, mean=0.0, std=sigma)
        self._init_decay(decay)


class NoExploration(TensorDictModuleBase):
    """``exploration=none``: the policy's action as it is (SAC explores by sampling its own policy).

    It has the exploration modules' face: ``step(frames)`` (nothing to decay) and a
    ``noise_scale`` of 0.
    """

    def __init__(self):
        super().__init__()
        self.in_keys, self.out_keys = [], []

    @property
    def noise_scale(self) -> torch.Tensor:
        return torch.zeros(())

    def step(self, frames: int = 1) -> None:
        pass

    def half_life(self) -> float:
        return math.inf

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict


#: ``exploration.kind`` -> ``f(spec, sigma, theta, dt, decay) -> noise module`` (sigma in action units).
EXPLORATION: Registry = Registry("exploration.kind")


@EXPLORATION.register("ou")
def _ou(spec, sigma: float, theta: float, dt: float, decay: float) -> GeometricOU:
    return GeometricOU(spec, sigma=sigma, theta=theta, dt=dt, decay=decay)


@EXPLORATION.register("gaussian")
def _gaussian(spec, sigma: float, theta: float, dt: float, decay: float) -> GeometricGaussian:
    return GeometricGaussian(spec, sigma=sigma, decay=decay)


@EXPLORATION.register("none")
def _none(spec, sigma: float, theta: float, dt: float, decay: float) -> NoExploration:
    return NoExploration()


def make_exploration(actor, action_spec, kind: str, sigma_pct: float, decay: float, theta: float = 0.15,
                     dt: float = 1.0):
    """Exploratory policy ``actor -> noise``, and the noise module (``kind``: a name of ``EXPLORATION``).

    ``sigma_pct`` is a percentage of the action's span (SPEC: 1.5 % of the 100 % travel). The
    action spans ``action_span(action_spec)`` units: [-1, 1] (the affine map), so ``2 sigma_pct
    / 100`` in action units (0.03); or 100 (the action in %), so ``sigma_pct``. Under
    ``action=incremental|residual_pi`` the same [-1, 1] action is ``delta_max`` % of command
    (``u = u_ref + delta_max a``), so the command's noise is ``sigma_pct x delta_max / 50`` %
    (0.3 % at the default delta_max 10), not ``sigma_pct`` % (a reading, kept: the wear study ran
    with it; README "Config groups").
    """
    sigma = action_span(action_spec) * sigma_pct / 100.0
    noise = EXPLORATION.get(kind)(action_spec, sigma=sigma, theta=theta, dt=dt, decay=decay)
    return TensorDictSequential(actor, noise), noise
