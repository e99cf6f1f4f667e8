"""``make_agent``: the trainable agent of the ``agent=`` and ``algo=`` configs, generic over its loss.

An :class:`Agent` is everything training touches of an algorithm: the actor (exported as
``policy.pt``), the exploratory policy the collector runs and its noise, the TorchRL loss module
with its target networks and their updater, one optimiser with a parameter group per network,
and the update's phases. ``state_dict``/``load_state_dict`` cover all of it (the checkpoint's
``loss``, ``optim`` and ``exploration`` entries), and :func:`make_update` builds one gradient
update from the phases. The recipe (``training.stage.train_stage``) talks to this face only.

The algorithms (``algo=``, ``ALGORITHMS``), each on TorchRL's loss:

========  ============  ==========================================  ===============================
``algo``  loss          networks                                    update phases
========  ============  ==========================================  ===============================
ddpg      ``DDPGLoss``  actor, critic, both with targets            one: actor + critic, then targets
td3       ``TD3Loss``   actor, 2 critics, all with targets          critic every update; actor and
                                                                    targets every ``policy_delay``-th
sac       ``SACLoss``   ``TanhNormal`` actor, 2 critics (targets),  one: actor + critics + alpha,
                        ``log alpha``                               then the critics' targets
========  ============  ==========================================  ===============================

What TD3 and SAC need beyond the DDPG path (the seams for N agents stacked behind this face):
two critics (``TD3Loss``/``SACLoss`` stack them, ``qvalue_network_params`` has a leading 2),
the actor delay (``UpdatePhase.every``, counted from ``make_update(first_update=...)``, which
the recipe sets from the checkpointed update count), a third optimiser group for ``log alpha``
(SAC, at ``algo.lr_alpha``, not gradient-clipped), an optimiser step per phase over its own
groups (``UpdatePhase.groups``), and the algorithm's own signature entries (``Agent.signature``).
CAPS (``agent.caps``) adds its terms to the phase holding the actor loss, for every algorithm.

Other seams: another actor head (``tanh``, or the author-code reading's ``linear``, which SAC refuses):
``agents.ddpg.ACTOR_HEADS``. N agents in one process (``agents.stacking``): N agents of one
algorithm, each built here from its own seed, whose ``networks`` are stacked, whose
``loss_factory`` builds the algorithm's loss once over the stacked networks (TD3: a
``StackedTD3Loss``, the smoothing noise given per agent; SAC: a ``StackedSACLoss``, one
``log alpha`` per agent and its actor's two reparameterisation draws given), whose
``terms_factory`` builds CAPS's terms over them (one mean per agent), and whose ``stack_phases``
gives the update's phases over that loss with the random inputs each agent draws from its own
stream (``UpdatePhase.draws``). DDPG, TD3 and SAC declare them, with or without CAPS.
"""

from __future__ import annotations

import types
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.data import Unbounded

from valve_torchrl.agents.caps import (
    CAPS_PERTURBED_KEY,
    CAPSRegularizer,
    DeterministicAction,
    make_caps,
)
from valve_torchrl.agents.ddpg import (
    action_span,
    make_actor,
    make_critic,
    make_exploration,
    make_loss,
)
from valve_torchrl.agents.export import export_policy
from valve_torchrl.agents.fast_path import FusedAdamStep, clip_grad_norms_
from valve_torchrl.agents.sac import SAC_NOISE_KEY, make_sac_actor, make_sac_loss, stacked_sac_actor
from valve_torchrl.agents.td3 import TARGET_NOISE_KEY, make_td3_loss
from valve_torchrl.config import AgentConfig, AlgoConfig, ExplorationConfig
from valve_torchrl.registry import ConfigError, Registry

__all__ = ["ACTORS", "ALGORITHMS", "DDPG_KEYS", "TRANSITION_KEYS", "Agent", "UpdatePhase", "compiled",
           "forget_graphs_unless", "make_agent", "make_update", "update_fn"]

#: The batch entries the three losses read, in the order the update takes them.
TRANSITION_KEYS = ("observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"),
                   ("next", "terminated"))
DDPG_KEYS = TRANSITION_KEYS  # the name the DDPG path knew them by


@dataclass
class UpdatePhase:
    """One optimiser step within a gradient update.

    Attributes
    ----------
    forward : callable
        ``batch -> mapping`` holding at least ``loss_names`` (a TorchRL loss module, or one of its
        partial losses); with ``td_error`` it also writes the batch's ``"td_error"`` into it.
    loss_names : tuple of str
        The outputs summed into the phase's objective, in that order.
    clip : list of list of Tensor
        The networks whose gradients it clips, each to ``agent.grad_clip`` on its own.
    groups : tuple of int, optional
        The optimiser's parameter groups it steps; ``None``: all.
    every : int
        It runs on the updates whose (1-based) index is a multiple of ``every`` (TD3's delay).
    target_update : bool
        The soft target update follows it.
    td_error : bool
        Its forward scores the batch (``"td_error"``) for a prioritized sampler.
    draws : tuple of (tuple of keys, source key, callable)
        The random inputs its forward reads when N agents are stacked (``agents.stacking``): the
        stacked update draws ``batch[keys[k]] = draw(batch[source])[k]`` for each agent from that
        agent's own stream before the forward, where a separate run's loss draws them itself from
        the global RNG (CAPS's spatial perturbations, TD3's target smoothing noise, SAC's two
        reparameterisation draws, drawn in one call as its compiled loss draws their seeds).
    """

    forward: Callable[[TensorDictBase], Mapping]
    loss_names: tuple[str, ...]
    clip: list[list[torch.Tensor]]
    groups: tuple[int, ...] | None = None
    every: int = 1
    target_update: bool = True
    td_error: bool = True
    draws: tuple[tuple, ...] = ()


@dataclass
class Agent:
    """An algorithm's trainable parts behind one face (see the module doc)."""

    actor: nn.Module  # observation -> action; its deterministic mode is what policy.pt exports
    policy: nn.Module  # the exploratory policy the collector runs (actor, then noise)
    noise: nn.Module  # the exploration module; ``noise.step(frames)`` decays it
    loss: nn.Module  # the TorchRL loss module, target networks included
    target_updater: object  # ``step()`` after each optimiser step (SoftUpdate and kin)
    optim: torch.optim.Optimizer
    param_groups: list[list[torch.Tensor]]  # one per network, each gradient-clipped on its own
    in_keys: tuple  # the batch entries the loss reads, in the update's argument order
    loss_names: tuple[str, ...]  # the loss outputs the update reports (metrics.csv's loss columns)
    fast_path: bool = True  # the update's private-API fast paths (agents.fast_path)
    phases: tuple[UpdatePhase, ...] | None = None  # None: one phase, ``loss`` summed over ``loss_names``
    signature: dict = field(default_factory=dict)  # the algorithm's structure a checkpoint must match
    #: The modules the loss was built from, by role (``actor``, ``critic``, ...): they share
    #: their parameters with ``loss``. ``agents.stacking`` stacks them over agents.
    networks: dict[str, nn.Module] = field(default_factory=dict)
    #: ``loss_factory(networks, reduction) -> (loss, target_updater)``: this agent's loss over
    #: other networks of the same roles (the stacked ones), with its hyperparameters, in the form
    #: a stacked update runs (TD3: the smoothing noise read from the batch). ``None``: the agent
    #: cannot be stacked.
    loss_factory: Callable[..., tuple[nn.Module, object]] | None = None
    #: ``stack_phases(loss, terms) -> phases``: the update's phases over another loss (the
    #: stacked one) and its added terms (or None), as ``UpdatePhase``s with their ``draws``
    #: (``clip`` unused: the stack clips each group of ``param_groups``).
    stack_phases: Callable[[nn.Module, nn.Module | None], tuple[UpdatePhase, ...]] | None = None
    #: ``terms_factory(networks) -> module``: the terms added to the loss's outputs (CAPS), over
    #: other networks of the same roles, each term reduced per agent of a ``(N, B)`` batch
    #: (``agents.caps.CAPSRegularizer(agent_dim=True)``); ``None``: no added terms.
    terms_factory: Callable[[dict[str, nn.Module]], nn.Module] | None = None

    def update_phases(self) -> tuple[UpdatePhase, ...]:
        """The update's phases (DDPG's one phase when ``phases`` is unset)."""
        if self.phases is not None:
            return self.phases
        return (UpdatePhase(forward=self.loss, loss_names=self.loss_names, clip=self.param_groups),)

    def state_dict(self) -> dict:
        """The checkpoint's ``loss`` (networks and targets), ``optim`` and ``exploration`` entries."""
        return {"loss": self.loss.state_dict(), "optim": self.optim.state_dict(),
                "exploration": self.noise.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optim.load_state_dict(state["optim"])
        self.noise.load_state_dict(state["exploration"])

    def export(self, path: str | Path, obs_loc, obs_scale, action_spec, agent_dt: float, io=None, *,
               actor: nn.Module | None = None, **declared) -> Path:
        """Write the actor's deterministic mode (or ``actor``'s: a kept copy, ``training.keep``) as
        ``policy.pt`` (``agents.export``), declaring ``io`` (a ``PolicyIO``; default: the paper's) and
        ``declared``: the face's head, command map, bounds and declarations."""
        return export_policy(self.actor if actor is None else actor, obs_loc, obs_scale, action_spec, agent_dt, path,
                             io, **declared)


#: ``algo.name`` -> ``builder(agent_cfg, algo_cfg, exploration_cfg, action_spec, *, fast_path, obs_dim) -> Agent``.
ALGORITHMS: Registry[Callable[..., Agent]] = Registry("algo.name")
#: ``algo.name`` -> ``actor(action_spec, agent.actor config, obs_dim)``: the one map from a run's (or a
#: checkpoint signature's) algorithm to its actor factory (``agents.rebuild`` uses it too).
ACTORS: Registry[Callable[..., nn.Module]] = Registry("algo.name")


@ACTORS.register("ddpg")
@ACTORS.register("td3")
def _deterministic_actor(action_spec, actor_cfg, obs_dim: int) -> nn.Module:
    return make_actor(action_spec, actor_cfg.hidden, actor_cfg.activation, obs_dim=obs_dim, head=actor_cfg.head)


@ACTORS.register("sac")
def _sac_actor(action_spec, actor_cfg, obs_dim: int) -> nn.Module:
    if actor_cfg.head != "tanh":
        raise ConfigError(f"agent.actor.head must be 'tanh' with algo=sac (its TanhNormal bounds the action to the "
                          f"spec), got {actor_cfg.head!r}")
    if isinstance(action_spec, Unbounded):  # TanhNormal needs finite bounds to map its tanh to
        raise ConfigError("algo=sac bounds the action to its spec, but the action spec is Unbounded "
                          "(env.command_map=identity with valve.clip=false); use valve.clip=true (spec Bounded(0, 100)) "
                          "or algo=ddpg|td3 with agent.actor.head=linear")
    return make_sac_actor(action_spec, actor_cfg.hidden, actor_cfg.activation, obs_dim)


def _critics(agent: AgentConfig, obs_dim: int, act_dim: int, n: int) -> list[nn.Module]:
    """``n`` critics of the paper's shape, each built (and initialised) on its own."""
    return [make_critic(agent.critic.state_cells, agent.critic.action_cells, obs_dim=obs_dim, act_dim=act_dim)
            for _ in range(n)]


class _WithCAPS:
    """A phase's forward with the CAPS terms added to its outputs (``agents.caps``)."""

    def __init__(self, forward: Callable[[TensorDictBase], Mapping], caps: CAPSRegularizer):
        self.forward, self.caps = forward, caps

    def __call__(self, batch: TensorDictBase) -> dict:
        out = self.forward(batch)
        return {**dict(out.items()), **self.caps(batch)}


def _half_travel(action_spec) -> float:
    """Action units per half of the valve's travel: 1 under the affine map, 50 under the identity map."""
    return action_span(action_spec) / 2.0


def _caps_terms(actor, agent: AgentConfig, action_spec) -> tuple[CAPSRegularizer | None, tuple[str, ...]]:
    caps = make_caps(DeterministicAction(actor), agent.caps, action_scale=_half_travel(action_spec))
    return caps, (caps.loss_names if caps is not None else ())


def _stacked_caps(networks: dict[str, nn.Module], *, agent: AgentConfig, action_spec) -> CAPSRegularizer:
    """The CAPS terms over stacked actors (``Agent.terms_factory``): one mean per agent."""
    return make_caps(DeterministicAction(networks["actor"]), agent.caps, action_scale=_half_travel(action_spec),
                     agent_dim=True)


@ALGORITHMS.register("ddpg")
def _ddpg(agent: AgentConfig, algo: AlgoConfig, exploration: ExplorationConfig, action_spec, *, fast_path: bool,
          obs_dim: int) -> Agent:
    """The paper's DDPG: actor, two-path critic, ``DDPGLoss``, OU noise, one Adam for both."""
    actor = ACTORS.get("ddpg")(action_spec, agent.actor, obs_dim)
    critic, = _critics(agent, obs_dim, action_spec.shape[-1], 1)
    loss_factory = partial(_ddpg_loss, gamma=agent.gamma, tau=agent.tau, fast_path=fast_path)
    loss, target_updater = loss_factory({"actor": actor, "critic": critic})
    policy, noise = make_exploration(actor, action_spec, exploration.kind, exploration.sigma_pct,
                                     exploration.decay, theta=exploration.theta, dt=agent.dt)
    # One fused Adam, a group per network (the paper's two learning rates)
    actor_params = list(loss.actor_network_params.values(True, True))
    critic_params = list(loss.value_network_params.values(True, True))
    optim = torch.optim.Adam([{"params": actor_params, "lr": agent.lr_actor},
                              {"params": critic_params, "lr": agent.lr_critic}], fused=True)
    names = ("loss_actor", "loss_value")
    caps, caps_names = _caps_terms(actor, agent, action_spec)
    phases = None if caps is None else (  # without CAPS: the default phase, today's update exactly
        UpdatePhase(forward=_WithCAPS(loss, caps), loss_names=(*names, *caps_names), clip=[actor_params, critic_params]),)
    return Agent(actor=actor, policy=policy, noise=noise, loss=loss, target_updater=target_updater, optim=optim,
                 param_groups=[actor_params, critic_params], in_keys=TRANSITION_KEYS,
                 loss_names=(*names, *caps_names), fast_path=fast_path, phases=phases,
                 networks={"actor": actor, "critic": critic}, loss_factory=loss_factory,
                 terms_factory=None if caps is None else partial(_stacked_caps, agent=agent, action_spec=action_spec),
                 stack_phases=partial(_ddpg_stack_phases, names=(*names, *caps_names)))


def _caps_draws(terms) -> tuple[tuple, ...]:
    """The spatial term's perturbed observations, drawn per stacked agent (none without the term)."""
    if terms is None or not getattr(terms, "lambda_s", 0.0) > 0:
        return ()
    return (((CAPS_PERTURBED_KEY,), "observation", _one(terms.perturb)),)


class _one:
    """``draw`` returning its one tensor as a 1-tuple (``UpdatePhase.draws``)."""

    def __init__(self, draw: Callable[[torch.Tensor], torch.Tensor]):
        self.draw = draw

    def __call__(self, x: torch.Tensor) -> tuple[torch.Tensor]:
        return (self.draw(x),)


def _ddpg_stack_phases(loss, terms, *, names: tuple[str, ...]) -> tuple[UpdatePhase, ...]:
    """DDPG's one phase over the stacked loss (and CAPS's terms)."""
    forward = loss if terms is None else _WithCAPS(loss, terms)
    return (UpdatePhase(forward=forward, loss_names=names, clip=[], draws=_caps_draws(terms)),)


def _ddpg_loss(networks: dict[str, nn.Module], reduction: str = "mean", *, gamma: float, tau: float,
               fast_path: bool):
    return make_loss(networks["actor"], networks["critic"], gamma, tau, fast_path=fast_path, reduction=reduction)


class _TD3Critic:
    """TD3's critic phase: ``TD3Loss.value_loss``, the batch scored as ``TD3Loss.forward`` scores it."""

    def __init__(self, loss):
        self.loss = loss

    def __call__(self, batch: TensorDictBase) -> dict:
        loss_qvalue, metadata = self.loss.value_loss(batch)
        batch.set("td_error", metadata["td_error"].detach().max(0)[0])  # the larger of the two critics'
        return {"loss_qvalue": loss_qvalue}


class _TD3Actor:
    """TD3's actor phase: ``TD3Loss.actor_loss`` (``-Q_1(s, pi(s))``, the critics' parameters detached)."""

    def __init__(self, loss):
        self.loss = loss

    def __call__(self, batch: TensorDictBase) -> dict:
        return {"loss_actor": self.loss.actor_loss(batch)[0]}


@ALGORITHMS.register("td3")
def _td3(agent: AgentConfig, algo: AlgoConfig, exploration: ExplorationConfig, action_spec, *, fast_path: bool,
         obs_dim: int) -> Agent:
    """TD3: the DDPG's actor, two critics, ``TD3Loss``; critic phase every update, actor phase delayed."""
    actor = ACTORS.get("td3")(action_spec, agent.actor, obs_dim)
    critics = _critics(agent, obs_dim, action_spec.shape[-1], 2)
    half = _half_travel(action_spec)  # algo.policy_noise and noise_clip are in half-travel units under either map
    hyper = dict(gamma=agent.gamma, tau=agent.tau, policy_noise=algo.policy_noise * half,
                 noise_clip=algo.noise_clip * half, loss_function=algo.loss_function, fast_path=fast_path)
    loss, target_updater = make_td3_loss(actor, critics, action_spec, **hyper)
    policy, noise = make_exploration(actor, action_spec, exploration.kind, exploration.sigma_pct,
                                     exploration.decay, theta=exploration.theta, dt=agent.dt)
    actor_params = list(loss.actor_network_params.values(True, True))
    critic_params = list(loss.qvalue_network_params.values(True, True))  # both critics, stacked
    optim = torch.optim.Adam([{"params": actor_params, "lr": agent.lr_actor},
                              {"params": critic_params, "lr": agent.lr_critic}], fused=True)
    caps, caps_names = _caps_terms(actor, agent, action_spec)
    phases = _td3_phases(loss, caps, caps_names, int(algo.policy_delay), clip=(actor_params, critic_params))
    return Agent(actor=actor, policy=policy, noise=noise, loss=loss, target_updater=target_updater, optim=optim,
                 param_groups=[actor_params, critic_params], in_keys=TRANSITION_KEYS,
                 loss_names=("loss_actor", "loss_qvalue", *caps_names), fast_path=fast_path, phases=phases,
                 signature={"critics": len(critics), "policy_delay": int(algo.policy_delay)},
                 networks={"actor": actor, **{f"critic{i}": c for i, c in enumerate(critics)}},
                 loss_factory=partial(_td3_loss, action_spec=action_spec, **hyper),
                 terms_factory=None if caps is None else partial(_stacked_caps, agent=agent, action_spec=action_spec),
                 stack_phases=partial(_td3_stack_phases, caps_names=caps_names, policy_delay=int(algo.policy_delay)))


def _td3_phases(loss, caps, caps_names: tuple[str, ...], policy_delay: int, *, clip=((), ()),
                stacked: bool = False) -> tuple[UpdatePhase, UpdatePhase]:
    """TD3's critic phase (every update) and delayed actor phase (then the targets), over ``loss``."""
    actor_params, critic_params = clip
    actor_forward = _TD3Actor(loss) if caps is None else _WithCAPS(_TD3Actor(loss), caps)
    return (
        UpdatePhase(forward=_TD3Critic(loss), loss_names=("loss_qvalue",), clip=[list(critic_params)], groups=(1,),
                    target_update=False, td_error=True,
                    draws=(((TARGET_NOISE_KEY,), "action", _standard_normal_like),) if stacked else ()),
        UpdatePhase(forward=actor_forward, loss_names=("loss_actor", *caps_names), clip=[list(actor_params)],
                    groups=(0,), every=policy_delay, target_update=True, td_error=False,
                    draws=_caps_draws(caps) if stacked else ()),
    )


def _td3_stack_phases(loss, terms, *, caps_names: tuple[str, ...], policy_delay: int) -> tuple[UpdatePhase, ...]:
    """TD3's phases over the stacked ``StackedTD3Loss``: the smoothing noise drawn per agent."""
    return _td3_phases(loss, terms, caps_names, policy_delay, stacked=True)


def _standard_normal_like(action: torch.Tensor) -> tuple[torch.Tensor]:
    """``N(0, 1)`` like ``action``: the draw ``TD3Loss.value_loss`` makes (``torch.randn_like``)."""
    return (torch.randn_like(action),)


def _td3_loss(networks: dict[str, nn.Module], reduction: str = "mean", *, action_spec, gamma: float, tau: float,
              policy_noise: float, noise_clip: float, loss_function: str, fast_path: bool):
    """The stacked form of TD3's loss (``StackedTD3Loss``) over ``networks``' actor and critics."""
    critics = [networks[f"critic{i}"] for i in range(sum(role.startswith("critic") for role in networks))]
    return make_td3_loss(networks["actor"], critics, action_spec, gamma, tau, policy_noise=policy_noise,
                         noise_clip=noise_clip, loss_function=loss_function, fast_path=fast_path,
                         reduction=reduction, stacked=True)


@ALGORITHMS.register("sac")
def _sac(agent: AgentConfig, algo: AlgoConfig, exploration: ExplorationConfig, action_spec, *, fast_path: bool,
         obs_dim: int) -> Agent:
    """SAC: ``TanhNormal`` actor, two critics, ``SACLoss`` with its temperature, one phase."""
    actor = ACTORS.get("sac")(action_spec, agent.actor, obs_dim)
    critics = _critics(agent, obs_dim, action_spec.shape[-1], 2)
    hyper = dict(gamma=agent.gamma, tau=agent.tau, alpha_init=algo.alpha_init, fixed_alpha=algo.fixed_alpha,
                 target_entropy=algo.target_entropy, loss_function=algo.loss_function, fast_path=fast_path)
    loss, target_updater = make_sac_loss(actor, critics, action_spec, **hyper)
    policy, noise = make_exploration(actor, action_spec, exploration.kind, exploration.sigma_pct,
                                     exploration.decay, theta=exploration.theta, dt=agent.dt)
    actor_params = list(loss.actor_network_params.values(True, True))
    critic_params = list(loss.qvalue_network_params.values(True, True))
    groups = [{"params": actor_params, "lr": agent.lr_actor}, {"params": critic_params, "lr": agent.lr_critic}]
    if not algo.fixed_alpha:  # the temperature's own group; not gradient-clipped (a scalar, not a network)
        groups.append({"params": [loss.log_alpha], "lr": algo.lr_alpha})
    optim = torch.optim.Adam(groups, fused=True)
    names = ("loss_actor", "loss_qvalue", "loss_alpha")
    caps, caps_names = _caps_terms(actor, agent, action_spec)
    phases = None if caps is None else (
        UpdatePhase(forward=_WithCAPS(loss, caps), loss_names=(*names, *caps_names), clip=[actor_params, critic_params]),)
    return Agent(actor=actor, policy=policy, noise=noise, loss=loss, target_updater=target_updater, optim=optim,
                 param_groups=[actor_params, critic_params], in_keys=TRANSITION_KEYS,
                 loss_names=(*names, *caps_names), fast_path=fast_path, phases=phases,
                 signature={"critics": len(critics), "alpha": "fixed" if algo.fixed_alpha else "learned"},
                 networks={"actor": actor, **{f"critic{i}": c for i, c in enumerate(critics)}},
                 loss_factory=partial(_sac_loss, action_spec=action_spec, **hyper),
                 terms_factory=None if caps is None else partial(_stacked_caps, agent=agent, action_spec=action_spec),
                 stack_phases=partial(_sac_stack_phases, names=(*names, *caps_names)))


def _sac_loss(networks: dict[str, nn.Module], reduction: str = "mean", *, action_spec, **hyper):
    """The stacked form of SAC's loss (``StackedSACLoss``) over ``networks``' actor and critics."""
    critics = [networks[f"critic{i}"] for i in range(sum(role.startswith("critic") for role in networks))]
    n_agents = next(m for m in networks["actor"].modules() if hasattr(m, "n_agents")).n_agents
    return make_sac_loss(stacked_sac_actor(networks["actor"], action_spec), critics, action_spec, reduction=reduction,
                         n_agents=n_agents, **hyper)


def _sac_stack_phases(loss, terms, *, names: tuple[str, ...]) -> tuple[UpdatePhase, ...]:
    """SAC's one phase over the stacked ``StackedSACLoss``: the target's and the actor's draws given,
    drawn per agent in one call, then CAPS's (eager only: ``training.agents.check_stackable``)."""
    forward = loss if terms is None else _WithCAPS(loss, terms)
    draws = ((((("next", SAC_NOISE_KEY), SAC_NOISE_KEY), "action", _two_standard_normals_like),) + _caps_draws(terms))
    return (UpdatePhase(forward=forward, loss_names=names, clip=[], draws=draws),)


def _two_standard_normals_like(action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Two ``N(0, 1)`` draws like ``action``, in eager ``SACLoss``'s order: the target's next action
    (its ``qvalue_v2_loss`` runs first), then the actor's (``torch.distributions``' ``normal_``)."""
    return torch.empty_like(action).normal_(), torch.empty_like(action).normal_()


def make_agent(agent: AgentConfig, exploration: ExplorationConfig, action_spec, fast_path: bool = True, *,
               algo: AlgoConfig | None = None, obs_dim: int = 3) -> Agent:
    """The agent of ``algo`` (``algo.name``, a name of ``ALGORITHMS``; ``None``: DDPG).

    ``action_spec`` is the env's unbatched action spec and ``obs_dim`` the width of its
    ``observation`` (take both from the env's specs).
    """
    algo = algo if algo is not None else AlgoConfig()
    return ALGORITHMS.get(algo.name)(agent, algo, exploration, action_spec, fast_path=fast_path, obs_dim=obs_dim)


def make_update(agent: Agent, grad_clip: float, compile: bool, *, extra_keys: tuple = (), td_error: bool = False,
                first_update: int = 0):
    """One gradient update on a batch: per phase, loss, backward, clipping, optimiser step (and target update).

    The returned ``update(*tensors)`` takes the batch as the tensors of ``agent.in_keys`` (then
    ``extra_keys``, e.g. a prioritized sampler's ``priority_weight``) and returns the detached
    losses of ``agent.loss_names``, ``None`` for a loss whose phase did not run in this update
    (TD3's delayed actor), then the batch's ``td_error`` when ``td_error``. ``first_update`` is
    the number of updates already done (a resumed stage's), so a delayed phase keeps its rhythm.
    On the fast path (``agent.fast_path``) it clips with ``clip_grad_norms_``, steps Adam through
    ``FusedAdamStep`` and compiles with tensor guards only; on the public path it uses
    ``clip_grad_norm_``, ``Adam.step`` and Dynamo's default guards: the same numbers (tested).
    Build it after any ``agent.load_state_dict``.
    """
    fast = agent.fast_path
    return update_fn(agent.update_phases(), agent.loss_names, (*agent.in_keys, *extra_keys), agent.optim,
                     agent.target_updater, grad_clip, compile=compile, tensor_guards=fast, fused_clip=fast,
                     fused_adam_step=fast, td_error=td_error, first_update=first_update)


def update_fn(phases, loss_names, keys, optim, target_updater, grad_clip: float, *, compile: bool,
              tensor_guards: bool, fused_clip: bool, fused_adam_step: bool, cpp_wrapper: bool = True,
              td_error: bool = False, first_update: int = 0):
    """:func:`make_update` with each lever its own switch (the update benchmark's lever table).

    ``optim`` is a ``torch.optim.Adam(fused=True)`` when ``fused_adam_step`` (each phase then
    steps its groups through a ``FusedAdamStep``), else anything with ``step()`` and
    ``zero_grad(set_to_none)``, called as it is by every phase (``Adam.step`` steps exactly the
    parameters that have a gradient, so a phase steps its own networks).
    """

    def phase_forward(phase: UpdatePhase):
        scores = td_error and phase.td_error

        def forward(*tensors):
            td = TensorDict(dict(zip(keys, tensors, strict=True)), batch_size=[tensors[0].shape[0]])
            out = phase.forward(td)
            losses = [out[name] for name in phase.loss_names]
            total = losses[0]
            for term in losses[1:]:
                total = total + term
            return (total, *(term.detach() for term in losses), *((td.get("td_error"),) if scores else ()))

        return compiled(forward, compile, tensor_guards=tensor_guards, cpp_wrapper=cpp_wrapper,
                        role=("phase", phase.loss_names, phase.groups))

    def clip(groups) -> None:
        if fused_clip:
            clip_grad_norms_(groups, grad_clip)  # = clip_grad_norm_ per network, in one pass
        else:
            for group in groups:
                torch.nn.utils.clip_grad_norm_(group, grad_clip, foreach=True)

    steps = [(phase, phase_forward(phase), FusedAdamStep(optim, phase.groups) if fused_adam_step else optim)
             for phase in phases]
    position = {name: i for i, name in enumerate(loss_names)}
    count = [int(first_update)]

    def update(*tensors: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        count[0] += 1
        values: list[torch.Tensor | None] = [None] * len(loss_names)
        scored = None
        for phase, fwd, stepper in steps:
            if count[0] % phase.every:
                continue
            total, *rest = fwd(*tensors)
            if td_error and phase.td_error:
                scored = rest.pop()
            total.backward()
            clip(phase.clip)
            stepper.step()
            stepper.zero_grad(set_to_none=True)
            if phase.target_update:
                target_updater.step()
            for name, value in zip(phase.loss_names, rest, strict=True):
                values[position[name]] = value
        return (*values, scored) if td_error else tuple(values)

    update.stepper = steps[0][2]  # FusedAdamStep or the optimiser itself (tests read its short_steps)
    update.steppers = [s for _, _, s in steps]
    return update


#: The run configuration that torch.compile's caches in this process were filled for.
_GRAPHS_OF: list[str | None] = [None]


def forget_graphs_unless(signature: str) -> bool:
    """Clear torch.compile's caches unless they hold the graphs of ``signature``; whether it did.

    Dynamo keeps a compiled graph on the code object of the function it compiled, and the fast
    path keeps only its tensor guards (:func:`compiled`), so the loss modules' Python constants
    (CAPS's weights, gamma, TD3's smoothing noise) are not checked when a graph is reused. Two
    runs in one process (the jobs a joblib worker runs one after another, an Optuna search's
    trials, a test session) with other constants would run the first run's graphs: the CAPS
    screen of 2026-12-16 trained its lambda_t = 100 arm with lambda_t = 10 that way. So each run
    calls this first with its configuration (seed aside): another configuration clears the
    caches (``torch.compiler.reset``), the same one (the seeds of a sweep) keeps them.
    """
    if _GRAPHS_OF[0] is not None and _GRAPHS_OF[0] != signature:
        torch.compiler.reset()
        _GRAPHS_OF[0] = signature
        return True
    _GRAPHS_OF[0] = signature
    return False


def compiled(forward: Callable, compile: bool, *, tensor_guards: bool, cpp_wrapper: bool = True,
             role: Hashable | None = None) -> Callable:
    """``forward`` under ``torch.compile`` as the update compiles it (``forward`` itself if not ``compile``).

    Guards only on tensors (shapes, dtypes): the loss module's Python state is fixed for the
    whole run, and its default guards cost as much as the compiled forward itself (a run with
    other Python state first clears the caches: :func:`forget_graphs_unless`). The C++
    wrapper calls the graph's kernels from C++ instead of Python: about 20 % more updates/s
    for twice the compile time (once per process), with the same kernels and the same numbers.

    ``role`` names what this forward computes among the forwards of one code object in one run
    (an update's phases): each role runs on a code object of its own. Dynamo keeps its graphs on
    the code object, and tensor guards alone drop the check of which ``torch.compile`` wrapper
    (and which closure) a graph was compiled for, so two closures of one function on tensors of
    the same shapes share one graph: until this role, TD3's compiled actor phase ran its critic
    phase's graph (the actor never stepped; the critics stepped twice per update).
    """
    if not compile:
        return forward
    options = {"cpp_wrapper": cpp_wrapper}
    if tensor_guards:
        options["guard_filter_fn"] = torch.compiler.keep_tensor_guards_unsafe
    if role is not None:
        forward = _with_own_code(forward, role)
    return torch.compile(forward, dynamic=False, options=options)


#: (code object, role) -> the code object a role's forwards run on (one per role, kept across runs).
_CODES: dict[tuple, types.CodeType] = {}


def _with_own_code(forward: Callable, role: Hashable) -> Callable:
    """``forward`` (a plain function) on the code object of ``role`` (:func:`compiled`)."""
    code = _CODES.setdefault((forward.__code__, role), forward.__code__.replace())
    out = types.FunctionType(code, forward.__globals__, forward.__name__, forward.__defaults__, forward.__closure__)
    out.__kwdefaults__, out.__qualname__ = forward.__kwdefaults__, forward.__qualname__
    return out
