"""The paper's DDPG agent from TorchRL parts: actor, critic, loss, target updates, exploration.

- Actor ``obs -> FC(3) -> tanh -> FC(1) -> tanh`` (``agent=ddpg_paper``): a ``TensorDictModule``
  MLP ending in TorchRL's ``TanhModule``, which bounds it to the action spec [-1, 1].
- Critic: state path ``FC(50) -> ReLU -> FC(25)``, action path ``FC(25)``, summed, ``ReLU ->
  FC(1)`` (the paper's table and the author's code), as a ``ValueOperator``.
- ``DDPGLoss`` with delayed (target) actor and critic and a TD(0) estimator at ``gamma``;
  ``SoftUpdate`` at ``tau``.
- Ornstein-Uhlenbeck exploration in MATLAB's form (``GeometricOU``).

Factories take explicit arguments; every value comes from the ``agent=``/``exploration=`` YAML.
"""

from __future__ import annotations

import math

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import (
    MLP,
    AdditiveGaussianModule,
    OrnsteinUhlenbeckProcessModule,
    TanhModule,
    ValueOperator,
)
from torchrl.objectives import DDPGLoss, SoftUpdate, ValueEstimators

__all__ = [
    "FusedSoftUpdate",
    "GeometricGaussian",
    "GeometricOU",
    "TwoPathCritic",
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


def make_actor(action_spec: TensorSpec, hidden: list[int], activation: str, obs_dim: int = 3) -> TensorDictSequential:
    """Deterministic actor ``observation -> action`` in the spec's bounds.

    Parameters
    ----------
    action_spec : TensorSpec
        Bounded action spec, shape ``(..., 1)``.
    hidden : list of int
        Hidden widths; ``[3]`` with ``tanh`` is the paper's actor.
    activation : str
        Hidden activation (``tanh`` | ``relu`` | ``elu``).
    """
    mlp = MLP(in_features=obs_dim, out_features=action_spec.shape[-1], num_cells=list(hidden),
              activation_class=_activation(activation))
    body = TensorDictModule(mlp, in_keys=["observation"], out_keys=["action_preact"])
    head = TanhModule(in_keys=["action_preact"], out_keys=["action"], spec=action_spec)
    return TensorDictSequential(body, head)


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


def make_loss(actor, critic, gamma: float, tau: float) -> tuple[DDPGLoss, SoftUpdate]:
    """``DDPGLoss`` (target actor and critic, TD(0) at ``gamma``) and its ``SoftUpdate(tau)``."""
    loss = DDPGLoss(actor, critic, loss_function="l2", delay_actor=True, delay_value=True)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss, FusedSoftUpdate(loss, tau=tau)


class FusedSoftUpdate(SoftUpdate):
    """``SoftUpdate`` with one fused ``torch._foreach_lerp_`` over all targets.

    TorchRL's ``SoftUpdate.step`` lerps each parameter in a Python loop (about 0.3 ms for the
    paper's networks); the math here is the same, ``target <- target + tau (source - target)``,
    in one call (about 0.02 ms).
    """

    _pairs: tuple[list[torch.Tensor], list[torch.Tensor]] | None = None

    def step(self) -> None:
        if self._pairs is None:
            super().step()  # checks initialisation and materialises the targets once
            keys = list(self._sources.keys(True, True))
            sources = [self._sources.get(k).data for k in keys]
            targets = [self._targets.get(f"target_{k}" if isinstance(k, str) else ("target_" + k[0], *k[1:])).data
                       for k in keys]
            self._pairs = (targets, sources)
            return
        torch._foreach_lerp_(self._pairs[0], self._pairs[1], 1.0 - self.eps)


def clip_grad_norms_(groups: list[list[torch.Tensor]], max_norm: float) -> None:
    """``torch.nn.utils.clip_grad_norm_(group, max_norm, foreach=True)`` for each group, in one pass.

    The same ops in the same order as ``clip_grad_norm_`` (per-tensor norms by ``_foreach_norm``,
    the group's total by ``vector_norm`` of their stack, ``clamp(max_norm / (total + 1e-6),
    max=1)``, ``_foreach_mul_``), so the result is bit-identical (tested), but with one
    ``_foreach_norm`` for every group and without its per-call grouping by device: about 0.05 ms
    less per DDPG update (two groups, the actor's and the critic's). Parameters without a gradient
    are skipped, as ``clip_grad_norm_`` skips them; every gradient must be on one device.
    """
    grads = [[p.grad for p in group if p.grad is not None] for group in groups]
    flat = [g for gs in grads for g in gs]
    if not flat:
        return
    norms = torch._foreach_norm(flat, 2.0)
    start = 0
    for gs in grads:
        if not gs:
            continue
        total = torch.linalg.vector_norm(torch.stack(norms[start : start + len(gs)]), 2.0)
        start += len(gs)
        torch._foreach_mul_(gs, torch.clamp(max_norm / (total + 1e-6), max=1.0))


class FusedAdamStep:
    """``optim.step()`` of a ``torch.optim.Adam(fused=True)`` without its per-call Python work.

    ``Adam.step`` spends about 0.1 ms a call here on bookkeeping (profiler hooks, re-gathering
    the state of every parameter, grouping tensors by device) around a fused kernel that takes
    0.03 ms: a tenth of a whole DDPG update. Once the optimiser's own step has created the state,
    this calls the same two ops that ``Adam``'s fused path calls, ``_foreach_add_`` on the step
    counts and ``torch._fused_adam_``, with each group's current hyperparameters, on the
    optimiser's own state tensors: the result is bit-identical (tested), and
    ``optim.state_dict()`` stays the checkpoint.

    The short way is taken only when it does what ``Adam.step`` would: every parameter with state
    has a gradient and every other has none (the actor's ``TanhModule`` bounds sit in its group
    and never get one). Anything else, and any group feature the fused call would need more
    arguments for (amsgrad, maximize, a tensor learning rate), goes through ``optim.step`` and the
    state is gathered again. Build it after any ``optim.load_state_dict``.
    """

    def __init__(self, optim: torch.optim.Adam):
        if not optim.defaults.get("fused"):
            raise ValueError("FusedAdamStep needs torch.optim.Adam(..., fused=True)")
        self.optim = optim
        self._groups: list[tuple[dict, list, list, list, list, list]] | None = None
        self.short_steps = 0  # steps taken the short way (for tests and diagnostics)
        self._supported = not any(g["amsgrad"] or g["maximize"] or g.get("decoupled_weight_decay")
                                  or isinstance(g["lr"], torch.Tensor) for g in optim.param_groups)

    def _gather(self) -> list[tuple[dict, list, list, list, list, list]] | None:
        """Per group: the parameters with state (and their state tensors), and those without."""
        groups = []
        for g in self.optim.param_groups:
            active = [p for p in g["params"] if self.optim.state.get(p)]
            idle = [p for p in g["params"] if not self.optim.state.get(p)]
            if len({(p.device, p.dtype) for p in active}) > 1:
                return None
            states = [self.optim.state[p] for p in active]
            groups.append((g, active, idle, [st["exp_avg"] for st in states], [st["exp_avg_sq"] for st in states],
                           [st["step"] for st in states]))
        return groups

    def _ready(self) -> bool:
        return self._groups is not None and all(
            all(p.grad is not None for p in active) and all(p.grad is None for p in idle)
            for _, active, idle, *_ in self._groups)

    @property
    def short(self) -> bool:
        """Whether the next step can take the short way (tests read it)."""
        return self._ready()

    @torch.no_grad()
    def step(self) -> None:
        if not self._ready():
            self.optim.step()
            self._groups = self._gather() if self._supported else None
            return
        for g, active, _, exp_avgs, exp_avg_sqs, steps in self._groups:
            if not active:
                continue
            torch._foreach_add_(steps, 1)
            beta1, beta2 = g["betas"]
            torch._fused_adam_(active, [p.grad for p in active], exp_avgs, exp_avg_sqs, [], steps,
                               amsgrad=False, lr=g["lr"], beta1=beta1, beta2=beta2,
                               weight_decay=g["weight_decay"], eps=g["eps"], maximize=False,
                               grad_scale=None, found_inf=None)
        self.short_steps += 1

    def zero_grad(self, set_to_none: bool = True) -> None:
        if not (set_to_none and self._groups is not None):
            self.optim.zero_grad(set_to_none=set_to_none)
            return
        for _, active, idle, *_ in self._groups:  # what Adam.zero_grad(set_to_none=True) does
            for p in (*active, *idle):
                p.grad = None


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


def make_exploration(actor, action_spec, kind: str, sigma_pct: float, decay: float, theta: float = 0.15,
                     dt: float = 1.0):
    """Exploratory policy ``actor -> noise``, and the noise module.

    ``sigma_pct`` is in valve-% units (SPEC: 1.5 % of the 100 % travel); the action spans
    [-1, 1] for the travel, so it is ``2 sigma_pct / 100`` in action units (0.03).
    """
    sigma = 2.0 * sigma_pct / 100.0
    if kind == "ou":
        noise = GeometricOU(action_spec, sigma=sigma, theta=theta, dt=dt, decay=decay)
    elif kind == "gaussian":
        noise = GeometricGaussian(action_spec, sigma=sigma, decay=decay)
    else:
        raise ValueError(f"exploration.kind must be 'ou' or 'gaussian', got {kind!r}")
    return TensorDictSequential(actor, noise), noise
