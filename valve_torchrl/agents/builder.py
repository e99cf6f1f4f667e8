"""``make_agent``: the trainable agent of an ``agent=`` config, generic over its loss (``agent.algo``).

An :class:`Agent` is everything training touches of an algorithm: the actor (exported as
``policy.pt``), the exploratory policy the collector runs and its noise, the TorchRL loss module
with its target networks and their updater, and one optimiser with a parameter group per network.
``state_dict``/``load_state_dict`` cover all of it (the checkpoint's ``loss``, ``optim`` and
``exploration`` entries), and :func:`make_update` builds one gradient update for any loss module
whose outputs named ``agent.loss_names`` sum to the objective. The recipe
(``training.stage.train_stage``) talks to this face only, so the seams of the open issues are:

- another algorithm (``agent.algo=td3|sac``): a builder registered in ``ALGORITHMS`` that returns
  an ``Agent`` with its loss (``TD3Loss``, ``SACLoss``), its ``loss_names``, its parameter groups
  (each clipped on its own) and the actor to export;
- another actor head (``tanh``, or the author-code reading's ``linear``): ``agents.ddpg.ACTOR_HEADS``;
- N agents in one process: an ``Agent`` whose modules hold stacked parameters behind the same
  face (``policy``, ``loss``, ``param_groups``, ``state_dict``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDict
from torch import nn

from valve_torchrl.agents.ddpg import make_actor, make_critic, make_exploration, make_loss
from valve_torchrl.agents.export import export_policy
from valve_torchrl.agents.fast_path import FusedAdamStep, clip_grad_norms_
from valve_torchrl.config import AgentConfig, ExplorationConfig
from valve_torchrl.registry import Registry

__all__ = ["ALGORITHMS", "DDPG_KEYS", "Agent", "make_agent", "make_update", "update_fn"]

#: The batch entries ``DDPGLoss`` reads, in the order the update takes them.
DDPG_KEYS = ("observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"),
             ("next", "terminated"))


@dataclass
class Agent:
    """An algorithm's trainable parts behind one face (see the module doc)."""

    actor: nn.Module  # observation -> action, deterministic: what policy.pt exports
    policy: nn.Module  # the exploratory policy the collector runs (actor, then noise)
    noise: nn.Module  # the exploration module; ``noise.step(frames)`` decays it
    loss: nn.Module  # the TorchRL loss module, target networks included
    target_updater: object  # ``step()`` after each optimiser step (SoftUpdate and kin)
    optim: torch.optim.Optimizer
    param_groups: list[list[torch.Tensor]]  # one per network, each gradient-clipped on its own
    in_keys: tuple  # the batch entries the loss reads, in the update's argument order
    loss_names: tuple[str, ...]  # the loss outputs summed into the objective
    fast_path: bool = True  # the update's private-API fast paths (agents.fast_path)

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
        """Write the actor (or ``actor``: a kept copy, ``training.keep``) as ``policy.pt`` (``agents.export``),
        declaring ``io`` (a ``PolicyIO``; default: the paper's) and ``declared``: the face's head,
        command map, bounds and declarations."""
        return export_policy(self.actor if actor is None else actor, obs_loc, obs_scale, action_spec, agent_dt, path,
                             io, **declared)


#: ``agent.algo`` -> ``builder(agent_cfg, exploration_cfg, action_spec, fast_path, obs_dim=3) -> Agent``.
ALGORITHMS: Registry[Callable[..., Agent]] = Registry("agent.algo")


@ALGORITHMS.register("ddpg")
def _ddpg(agent: AgentConfig, exploration: ExplorationConfig, action_spec, fast_path: bool, obs_dim: int = 3) -> Agent:
    """The paper's DDPG: actor, two-path critic, ``DDPGLoss``, OU noise, one Adam for both."""
    actor = make_actor(action_spec, agent.actor.hidden, agent.actor.activation, obs_dim=obs_dim, head=agent.actor.head)
    critic = make_critic(agent.critic.state_cells, agent.critic.action_cells, obs_dim=obs_dim)
    loss, target_updater = make_loss(actor, critic, agent.gamma, agent.tau, fast_path=fast_path)
    policy, noise = make_exploration(actor, action_spec, exploration.kind, exploration.sigma_pct,
                                     exploration.decay, theta=exploration.theta, dt=agent.dt)
    # One fused Adam, a group per network (the paper's two learning rates)
    actor_params = list(loss.actor_network_params.values(True, True))
    critic_params = list(loss.value_network_params.values(True, True))
    optim = torch.optim.Adam([{"params": actor_params, "lr": agent.lr_actor},
                              {"params": critic_params, "lr": agent.lr_critic}], fused=True)
    return Agent(actor=actor, policy=policy, noise=noise, loss=loss, target_updater=target_updater, optim=optim,
                 param_groups=[actor_params, critic_params], in_keys=DDPG_KEYS,
                 loss_names=("loss_actor", "loss_value"), fast_path=fast_path)


def make_agent(agent: AgentConfig, exploration: ExplorationConfig, action_spec, fast_path: bool = True,
               obs_dim: int = 3) -> Agent:
    """The agent of ``agent.algo`` (a name of ``ALGORITHMS``) for an env's unbatched action spec and
    observation width ``obs_dim`` (the ``obs=`` kind's; 3 for the paper's)."""
    return ALGORITHMS.get(agent.algo)(agent, exploration, action_spec, fast_path, obs_dim=obs_dim)


def make_update(agent: Agent, grad_clip: float, compile: bool, *, extra_keys: tuple = (), td_error: bool = False):
    """One gradient update on a batch: loss, backward, clipping, optimiser step, target update.

    The returned ``update(*tensors)`` takes the batch as the tensors of ``agent.in_keys`` (then
    ``extra_keys``, e.g. a prioritized sampler's ``priority_weight``) and returns the detached
    losses of ``agent.loss_names`` (then the loss's per-sample ``td_error`` when ``td_error``).
    On the fast path (``agent.fast_path``) it clips with ``clip_grad_norms_``, steps Adam through
    ``FusedAdamStep`` and compiles with tensor guards only; on the public path it uses
    ``clip_grad_norm_``, ``Adam.step`` and Dynamo's default guards: the same numbers (tested).
    Build it after any ``agent.load_state_dict``.
    """
    fast = agent.fast_path
    return update_fn(agent.loss, agent.loss_names, (*agent.in_keys, *extra_keys),
                     FusedAdamStep(agent.optim) if fast else agent.optim, agent.target_updater, agent.param_groups,
                     grad_clip, compile=compile, tensor_guards=fast, fused_clip=fast, td_error=td_error)


def update_fn(loss_module, loss_names, keys, optim, target_updater, groups, grad_clip: float, *, compile: bool,
              tensor_guards: bool, fused_clip: bool, cpp_wrapper: bool = True, td_error: bool = False):
    """:func:`make_update` with each lever its own switch (the update benchmark's lever table).

    ``optim`` is anything with ``step()`` and ``zero_grad(set_to_none)``.
    """

    def forward(*tensors):
        td = TensorDict(dict(zip(keys, tensors, strict=True)), batch_size=[tensors[0].shape[0]])
        out = loss_module(td)
        losses = [out[name] for name in loss_names]
        total = losses[0]
        for term in losses[1:]:
            total = total + term
        return (total, *(term.detach() for term in losses), *((td.get("td_error"),) if td_error else ()))

    # Guards only on tensors (shapes, dtypes): the loss module's Python state is fixed for the
    # whole stage, and its default guards cost as much as the compiled forward itself. The C++
    # wrapper calls the graph's kernels from C++ instead of Python: about 20 % more updates/s
    # for twice the compile time (once per process), with the same kernels and the same numbers.
    options = {"cpp_wrapper": cpp_wrapper}
    if tensor_guards:
        options["guard_filter_fn"] = torch.compiler.keep_tensor_guards_unsafe
    fwd = torch.compile(forward, dynamic=False, options=options) if compile else forward

    def clip() -> None:
        if fused_clip:
            clip_grad_norms_(groups, grad_clip)  # = clip_grad_norm_ per network, in one pass
        else:
            for group in groups:
                torch.nn.utils.clip_grad_norm_(group, grad_clip, foreach=True)

    def update(*tensors: torch.Tensor) -> tuple[torch.Tensor, ...]:
        total, *rest = fwd(*tensors)
        total.backward()
        clip()
        optim.step()
        optim.zero_grad(set_to_none=True)
        target_updater.step()
        return tuple(rest)

    update.stepper = optim  # FusedAdamStep or the Adam itself (tests read its short_steps)
    return update
