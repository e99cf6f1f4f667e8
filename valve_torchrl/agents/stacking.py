"""N agents of one algorithm as one: stacked parameters, one batched loss, per-agent state.

:func:`stack_agents` takes N agents that ``make_agent`` built, each from its own seed exactly as
a separate run builds it, and returns an :class:`AgentStack`:

- every ``nn.Linear`` of the agents' networks (``Agent.networks``) becomes one
  :class:`AgentLinear`, whose ``weight`` and ``bias`` carry a leading agent dimension
  ``(N, ...)``, and the algorithm's own loss (``Agent.loss_factory``: ``DDPGLoss``, TD3's
  ``StackedTD3Loss``, SAC's ``StackedSACLoss``) is built once over the stacked networks, with
  ``reduction="none"``: it reads a batch of shape ``(N, B)``. A loss with an ensemble of critics (TD3's and SAC's two) stacks them
  itself along a leading dimension of its own, so its critic tensors are ``(2, N, ...)``: the
  ensemble first, because the loss vmaps over it, laid out agent-major in memory so that each
  agent's ``(2, ...)`` slice is one contiguous block, as in its separate run
  (``AgentStack.agent_dim``);
- each agent's own parameters and target parameters become views of the stacked tensors
  (``p.data = stacked[i]``), so every per-agent object stays what a separate run has: its actor
  (collection, validation, export), its loss module's ``state_dict`` (its checkpoint), its
  ``torch.optim.Adam`` (its own moments and step counts), its exploration module;
- :func:`make_agents_update` runs the algorithm's update phases (``Agent.stack_phases``: DDPG's
  one; TD3's critic phase on every update and actor phase on every ``policy_delay``-th update of
  each agent's own count), each one (compiled) forward and backward for all N agents. The loss
  of each agent is the mean over its own batch and the objective is their sum, so the gradient
  that reaches agent ``i``'s parameters is exactly its own loss's. Then, per agent taking the
  phase: its gradients clipped by its own norm per network (MATLAB's ``GradientThreshold``
  applies to each agent's gradient), its Adam step on the phase's parameter groups, its soft
  target update if the phase has one. What a phase draws at random (CAPS's perturbed
  observations, TD3's target smoothing noise, SAC's reparameterisation draws:
  ``UpdatePhase.draws``) each agent draws from its
  own stream before the forward, as its separate run's loss draws it from the global RNG. An
  agent with no update left in a block (``active`` false: a separate run would have stored
  fewer frames and so do fewer updates) keeps its parameters, targets and Adam state exactly.

**Equivalence with separate runs.** With ``matmul="per_agent"`` (``train.agents_matmul``, the
default) every matrix product is the one a separate run computes: ``F.linear`` on the agent's
own ``(B, in)`` slice and its own weight, the same ATen op on operands of the same shape and
layout; every other op is elementwise, or a reduction over the agent's own rows. An agent of a
stacked run is then bit-identical to its separate run (tested: DDPG and TD3 compiled and eager,
SAC eager; compiled SAC stacks are refused, ``training.agents.check_stackable``). With
``matmul="batched"`` each layer is one ``torch.baddbmm`` over agents: faster, but ATen's batched
product rounds differently from the single product for some shapes (a CPU ``bmm`` below 400
multiply-adds runs a plain loop, and a ``(B, K) @ (K, 1)`` product is a BLAS ``gemv`` when single;
measured: the actor's output layer and the critic's head and action path differ in the last
bit), so agents then match their separate runs to rounding over the first updates (measured:
at most 7e-6 absolute on any parameter after 5 updates at learning rates 1e-2 and 1e-1,
``tests/unit/test_stacking.py``) and drift apart after that, as two float32 runs do; no
distributional check of ``batched`` is written yet. Neither mode depends on which other agents
share the stack.

The clipping, Adam and target steps have a public path (``fast_path=False``: per agent
``clip_grad_norm_``, ``Adam.step``, TorchRL's ``SoftUpdate``) and a fast path with the
arithmetic of ``agents.fast_path`` in as few calls as bit-identity allows: the clipping norms as
row norms of the stacked gradients (``torch.linalg.vector_norm(dim=1)``), every agent's Adam step
counts in one ``(N, P)`` tensor per group (one ``add_``), one ``torch._fused_adam_`` per parameter group
over every active agent's views (not over the stacked tensors: the kernel's vectorised body and
scalar tail round differently, measured), one ``torch._foreach_lerp_`` over the stacked targets;
the two paths agree bit for bit (tested).
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Callable, Iterator, Sequence

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from valve_torchrl.agents.builder import Agent, compiled

__all__ = ["MATMULS", "AgentLinear", "AgentStack", "AgentsPolicy", "drawing_from", "make_agents_update",
           "stack_agents", "stack_networks", "standalone_copy"]

#: ``train.agents_matmul``: how a stacked linear layer multiplies (see the module doc).
MATMULS = ("per_agent", "batched")


class AgentLinear(nn.Module):
    """N ``nn.Linear`` layers of one shape, one per agent, as one layer with stacked parameters.

    ``weight`` is ``(N, out, in)`` and ``bias`` ``(N, out)``; the input is ``(N, ..., in)`` and
    the output ``(N, ..., out)``, agent ``i``'s rows through agent ``i``'s layer.
    """

    def __init__(self, layers: Sequence[nn.Linear], matmul: str = "per_agent"):
        super().__init__()
        if matmul not in MATMULS:
            raise ValueError(f"train.agents_matmul must be one of {list(MATMULS)}, got {matmul!r}")
        shapes = {(tuple(m.weight.shape), m.bias is None) for m in layers}
        if len(shapes) != 1:
            raise ValueError(f"AgentLinear: the layers differ in shape or bias: {sorted(shapes)}")
        self.weight = nn.Parameter(torch.stack([m.weight.detach() for m in layers]))
        if layers[0].bias is None:
            self.register_parameter("bias", None)
        else:
            self.bias = nn.Parameter(torch.stack([m.bias.detach() for m in layers]))
        self.matmul = matmul

    @property
    def n_agents(self) -> int:
        return self.weight.shape[0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.matmul == "per_agent":  # the separate run's op on the agent's own operands
            bias = self.bias
            return torch.stack([F.linear(x[i], self.weight[i], None if bias is None else bias[i])
                                for i in range(self.n_agents)])
        flat = x.reshape(x.shape[0], -1, x.shape[-1])
        if self.bias is None:
            out = torch.bmm(flat, self.weight.mT)
        else:
            out = torch.baddbmm(self.bias[:, None, :], flat, self.weight.mT)
        return out.reshape(*x.shape[:-1], out.shape[-1])

    def extra_repr(self) -> str:
        n, out, inp = self.weight.shape
        return f"agents={n}, in_features={inp}, out_features={out}, bias={self.bias is not None}, matmul={self.matmul}"


def stack_networks(modules: Sequence[nn.Module], matmul: str = "per_agent") -> nn.Module:
    """One module computing N modules of one architecture on an agent-first input ``(N, ...)``.

    A copy of ``modules[0]`` in which every ``nn.Linear`` is an :class:`AgentLinear` of the N
    modules' layers at that place (same attribute path, so the same ``state_dict`` keys, with a
    leading agent dimension). Every other layer must be parameter-free and act on the last
    dimension (activations, TorchRL's ``TanhModule``, sums of paths): those run once on the
    stacked tensor. Each module's linear parameters then view the stacked ones
    (``p.data = stacked[i]``), so the N modules keep working alone and see every update.

    Raises
    ------
    ValueError
        A layer with parameters that is not an ``nn.Linear`` (its stacking is not written).
    """
    template = copy.deepcopy(modules[0])
    for path, sub in list(template.named_modules()):
        if isinstance(sub, nn.Linear):
            layers = [m.get_submodule(path) for m in modules]
            stacked = AgentLinear(layers, matmul)
            for i, layer in enumerate(layers):
                layer.weight.data = stacked.weight.data[i]
                if layer.bias is not None:
                    layer.bias.data = stacked.bias.data[i]
            parent, _, name = path.rpartition(".")
            setattr(template.get_submodule(parent) if parent else template, name, stacked)
        elif any(True for _ in sub.parameters(recurse=False)):
            raise ValueError(f"stack_networks: {path or 'the network'} ({type(sub).__name__}) has parameters "
                             "and is not an nn.Linear; only linear layers are stacked over agents")
    return template


#: TorchRL's losses with an ensemble of Q networks (``TD3Loss``, ``SACLoss``) keep the ensemble's
#: parameters stacked along a leading dimension of their own (``vmap`` runs over it): under these
#: heads of the loss's state dict the agents' dimension is the second, ``(Q, N, ...)``.
ENSEMBLE_HEADS = ("qvalue_network_params", "target_qvalue_network_params")


class AgentStack:
    """N agents behind one batched loss (see the module doc); build it with :func:`stack_agents`.

    Attributes
    ----------
    agents : list of Agent
        The per-agent objects (actor, policy, noise, optimiser, loss module), on views.
    loss : nn.Module
        The algorithm's loss over the stacked networks, ``reduction="none"``.
    phases : tuple of UpdatePhase
        The update's phases over ``loss`` (``Agent.stack_phases``): what each forward returns,
        the optimiser groups it steps, its delay, whether the target update follows it, and the
        random inputs each agent draws for it from its own stream (``UpdatePhase.draws``).
    groups : list of list of (torch.Tensor, list of torch.Tensor)
        Per group of the agents' optimiser, in the group's order: each stacked parameter with a
        gradient, and the N agents' parameters that view it.
    clip_of : list of int or None
        Per optimiser group, its index in ``Agent.param_groups`` (the networks clipped each on
        its own), or None for a group that is not clipped (SAC's ``log alpha``).
    pairs : list of (torch.Tensor, torch.Tensor)
        Stacked (target, source) pairs of the soft target update.

    The agents' dimension of a stacked tensor is its first, but under ``ENSEMBLE_HEADS``, where
    it is the second (``(2, N, ...)`` for TD3's two critics: the loss's own ensemble dimension
    first, as ``TD3Loss`` vmaps over it). Those tensors are laid out in memory agent-major (a
    transposed ``(N, 2, ...)`` tensor), so that each agent's slice ``t[:, i]`` is one contiguous
    ``(2, ...)`` block, the layout of its separate run's tensor: its Adam, clipping norms and
    products then run on operands laid out as alone (:meth:`agent_dim`, :meth:`slice`).
    """

    def __init__(self, agents: Sequence[Agent], matmul: str = "per_agent"):
        first = agents[0]
        if first.loss_factory is None or not first.networks or first.stack_phases is None:
            raise ValueError(f"algo.name: the {type(first.loss).__name__} agent declares no networks, loss_factory "
                             "or stack_phases, so it cannot be stacked over agents")
        self.agents, self.matmul = list(agents), matmul
        self.loss_names, self.in_keys, self.fast_path = first.loss_names, first.in_keys, first.fast_path
        stacked = {role: stack_networks([a.networks[role] for a in self.agents], matmul) for role in first.networks}
        self.loss, _ = first.loss_factory(stacked, reduction="none")
        #: The terms added to the loss's outputs (CAPS), per agent, or None
        self.terms = first.terms_factory(stacked) if first.terms_factory is not None else None
        self.phases = tuple(first.stack_phases(self.loss, self.terms))
        self._dims: dict[int, int] = {}
        self._bind(agents)

    @property
    def draws_noise(self) -> bool:
        """Whether the update draws random numbers (CAPS's spatial term, TD3's target smoothing):
        each agent from its own stream."""
        return any(phase.draws for phase in self.phases)

    @property
    def n_agents(self) -> int:
        return len(self.agents)

    @property
    def device(self) -> torch.device:
        """Where the stacked parameters live: the update's batches go there."""
        return self.groups[0][0][0].device

    def agent_dim(self, t: torch.Tensor) -> int:
        """The agents' dimension of the stacked tensor ``t`` (of the loss, or its gradient's)."""
        return self._dims.get(id(t), 0)

    def slice(self, t: torch.Tensor, i: int, dim: int | None = None) -> torch.Tensor:
        """Agent ``i``'s view of the stacked tensor ``t`` (``dim``: its agents' dimension)."""
        return t.select(self.agent_dim(t) if dim is None else dim, i)

    def _bind(self, agents: Sequence[Agent]) -> None:
        """Make each agent's targets view the stacked ones (its parameters already do); index them."""
        big = self.loss.state_dict(keep_vars=True)
        n = len(agents)
        per_agent = [a.loss.state_dict(keep_vars=True) for a in agents]
        if any(set(sd) != set(big) for sd in per_agent):
            raise ValueError("AgentStack: the stacked loss and the agents' losses hold different entries")
        self.key_of: dict[int, str] = {}
        for key, t in big.items():
            mine = [sd[key] for sd in per_agent]
            one = tuple(mine[0].shape)
            dim = 1 if key.partition(".")[0] in ENSEMBLE_HEADS else 0
            if tuple(t.shape) == (*one[:dim], n, *one[dim:]):  # stacked: each agent views its slice
                with torch.no_grad():
                    if dim:  # agent-major in memory: each agent's (Q, ...) slice contiguous, as alone
                        t.data = t.data.movedim(dim, 0).contiguous().movedim(0, dim)
                    for i, m in enumerate(mine):
                        view = t.data.select(dim, i)
                        if m.data_ptr() != view.data_ptr():  # cloned by the loss (a target, an ensemble): copy, view
                            view.copy_(m)
                            m.data = view
                self.key_of[id(t)] = key
                if dim:
                    self._dims[id(t)] = dim
            elif tuple(t.shape) != one:
                raise ValueError(f"AgentStack: {key} is {tuple(t.shape)} stacked, {one} per agent")
        stacked_by_key = {k: big[k] for k in big if id(big[k]) in self.key_of}
        # Parameter groups, in each agent's group order (the clipping norm sums in that order)
        # (the optimiser's groups: SAC's third, log alpha, is stepped but not clipped)
        key_by_agent_param = {id(v): k for k, v in per_agent[0].items()}
        clip_groups = [{id(p) for p in group} for group in agents[0].param_groups]
        self.groups, self.clip_of = [], []
        for g, group in enumerate(agents[0].optim.param_groups):
            entries = []
            for j, p in enumerate(group["params"]):
                key = key_by_agent_param.get(id(p))
                if key in stacked_by_key and stacked_by_key[key].requires_grad:
                    entries.append((stacked_by_key[key], [a.optim.param_groups[g]["params"][j] for a in agents]))
            self.groups.append(entries)
            ids = {id(p) for p in group["params"]}
            self.clip_of.append(next((k for k, c in enumerate(clip_groups) if c == ids), None))
        # Soft-update pairs: each stacked target with its source (same key without "target_")
        self.pairs = []
        for key, t in stacked_by_key.items():
            head, _, rest = key.partition(".")
            if head.startswith("target_"):
                self.pairs.append((t, stacked_by_key[f"{head[len('target_'):]}.{rest}"]))

    # ------------------------------------------------------------------ per-agent views
    def state_dict(self, i: int) -> dict:
        """Agent ``i``'s checkpoint entries (``Agent.state_dict``), as standalone tensors.

        A view saved by ``torch.save`` carries its whole storage, every agent's parameters: the
        copy makes agent ``i``'s checkpoint the file a separate run writes.
        """
        return _standalone(self.agents[i].state_dict())

    def set_value_estimator(self, name: str, values: Sequence[float]) -> None:
        """Per-agent values of a scalar hyperparameter buffer of the value estimator (``gamma``).

        The stacked loss holds the first agent's; an axis over it (``agent.gamma``) needs one
        value per agent, broadcast over the ``(N, B, 1)`` batch.
        """
        estimator = getattr(self.loss, "_value_estimator", None)
        if estimator is None or not hasattr(estimator, name):
            raise ValueError(f"the {type(self.loss).__name__} has no value estimator {name!r} to vary over agents")
        old = getattr(estimator, name)
        setattr(estimator, name, torch.as_tensor(list(values), dtype=old.dtype, device=old.device).view(-1, 1, 1))


def stack_agents(agents: Sequence[Agent], matmul: str = "per_agent") -> AgentStack:
    """An :class:`AgentStack` of ``agents`` (restore their checkpoints first: it copies their targets)."""
    return AgentStack(agents, matmul)


def _standalone(obj):
    """``obj`` with every tensor cloned (dicts, lists and tuples walked)."""
    if isinstance(obj, torch.Tensor):
        return obj.detach().clone()
    if isinstance(obj, dict):
        return {k: _standalone(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(_standalone(v) for v in obj)
    return obj


# ------------------------------------------------------------------------------ the update
def make_agents_update(stack: AgentStack, grad_clip: Sequence[float], compile: bool,
                       streams: Sequence[torch.Generator] | None = None,
                       first_updates: Sequence[int] | None = None) -> Callable:
    """One gradient update of all agents of ``stack`` on a batch of shape ``(N, B)``.

    The returned ``update(active, *tensors)`` takes ``active``, an ``(N,)`` bool tensor, or the
    active agents' indices in ascending order (or None: all), and the tensors of ``stack.in_keys``,
    each ``(N, B, ...)``. It runs the phases of ``stack.phases`` in order, as a separate run's
    update runs its agent's (``agents.builder.make_update``): a phase runs for the active agents
    whose update count (``first_updates[i]`` plus the updates agent ``i`` took here) is a
    multiple of its ``every`` (TD3's delayed actor), steps their parameter groups of the phase,
    then their soft target update if the phase has one. It returns ``(losses, ran)``: per name of
    ``stack.loss_names`` the ``(N,)`` detached per-agent losses, and the ``(names, N)`` bool mask
    of the entries computed for an agent that took that phase (ignore the others: a padding
    batch's, or a phase the agent did not run). ``grad_clip`` holds each agent's clipping threshold.

    ``streams`` (one ``torch.Generator`` per agent) is required when a phase draws random inputs
    (``UpdatePhase.draws``: CAPS's spatial perturbations, TD3's target smoothing noise): each
    agent taking the phase draws its own from its stream, as its separate run's loss draws them
    from the global RNG at that update (with ``compile``, through a compiled draw: Inductor's
    generator, as the separate run's compiled loss draws them). Build it after any restore.
    """
    names, keys = stack.loss_names, stack.in_keys
    n = stack.n_agents
    if stack.draws_noise and (streams is None or len(streams) != n):
        raise ValueError(f"make_agents_update: the update draws random inputs per agent (agent.caps.lambda_s > 0, "
                         f"or TD3's target smoothing): {n} streams are needed")
    position = {name: j for j, name in enumerate(names)}
    steps = []
    for phase in stack.phases:
        draw_keys = tuple(key for outs, _, _ in phase.draws for key in outs)
        fwd = compiled(_phase_forward(phase, (*keys, *draw_keys)), compile, tensor_guards=stack.fast_path,
                       role=("stacked phase", phase.loss_names, phase.groups))  # a graph per phase
        draws = [(keys.index(source), len(outs), compiled(draw, compile, tensor_guards=stack.fast_path))
                 for outs, source, draw in phase.draws]
        steps.append((phase, fwd, draws, [position[name] for name in phase.loss_names]))
    stepper = (_FastSteps if stack.fast_path else _PublicSteps)(stack, grad_clip)
    counts = [int(c) for c in first_updates] if first_updates is not None else [0] * n
    if len(counts) != n:
        raise ValueError(f"first_updates: {len(counts)} counts for {n} agents")

    def update(active: torch.Tensor | Sequence[int] | None, *tensors: torch.Tensor):
        if active is None:
            who = list(range(n))
        elif isinstance(active, torch.Tensor):
            who = active.nonzero().flatten().tolist()
        else:  # the active agents' indices, ascending (no device sync)
            who = list(active)
        for i in who:
            counts[i] += 1
        values: list[torch.Tensor | None] = [None] * len(names)
        ran = [[False] * n for _ in names]
        for phase, fwd, draws, where in steps:
            due = [i for i in who if counts[i] % phase.every == 0]
            if not due:
                continue
            drawn = []
            for source, count, draw in draws:  # each agent's draws from its own stream, in its separate run's order
                base = tensors[source]
                outs = [base.clone() for _ in range(count)]
                for i in due:
                    with drawing_from(streams[i]):
                        for out, value in zip(outs, draw(base[i]), strict=True):
                            out[i] = value
                drawn += outs
            total, *losses = fwd(*tensors, *drawn)
            total.backward()
            stepper.step(due, phase.groups, phase.target_update)
            for j, value in zip(where, losses, strict=True):
                values[j] = value
                for i in due:
                    ran[j][i] = True
        like = next(v for v in values if v is not None) if any(v is not None for v in values) else None
        filled = tuple(v if v is not None else torch.zeros_like(like) for v in values) if like is not None else ()
        return filled, torch.tensor(ran, dtype=torch.bool)

    update.stepper = stepper
    return update


def _phase_forward(phase, keys: tuple) -> Callable:
    """The phase's objective on a ``(N, B)`` batch of ``keys``: the sum of the agents' losses, and each
    agent's losses (``phase.loss_names``), detached."""

    def forward(*tensors):
        td = TensorDict(dict(zip(keys, tensors, strict=True)), batch_size=tensors[0].shape[:2])
        out = phase.forward(td)
        # Each agent's loss is the mean over its own batch, as in a separate run; their sum is
        # the objective, so each agent's parameters get exactly their own loss's gradient.
        per_agent = [out[name] if out[name].dim() == 1 else out[name].flatten(1).mean(-1) for name in phase.loss_names]
        total = per_agent[0]
        for term in per_agent[1:]:
            total = total + term
        return (total.sum(), *(term.detach() for term in per_agent))

    return forward


class _Steps:
    """After a phase's backward: per agent taking it, clip, Adam step, zero the gradients, soft update."""

    def __init__(self, stack: AgentStack, grad_clip: Sequence[float]):
        if len(grad_clip) != stack.n_agents:
            raise ValueError(f"grad_clip: {len(grad_clip)} thresholds for {stack.n_agents} agents")
        self.stack, self.grad_clip = stack, [float(c) for c in grad_clip]
        self.all_groups = tuple(range(len(stack.groups)))

    def _grad_views(self, groups: tuple[int, ...]) -> dict[int, list[tuple[torch.Tensor, ...]]]:
        """``views[g][j][i]``: agent ``i``'s gradient of parameter ``j`` of group ``g``."""
        out = {}
        for g in groups:
            group = []
            for stacked, _ in self.stack.groups[g]:
                if stacked.grad is None:
                    raise RuntimeError("AgentStack: a stacked parameter got no gradient")
                group.append(stacked.grad.unbind(self.stack.agent_dim(stacked)))
            out[g] = group
        return out

    def _zero(self) -> None:
        for entries in self.stack.groups:
            for stacked, _ in entries:
                stacked.grad = None


class _PublicSteps(_Steps):
    """Each agent alone, through the public calls a separate run's public path makes."""

    def step(self, active: list[int], groups: tuple[int, ...] | None = None, target_update: bool = True) -> None:
        groups = self.all_groups if groups is None else tuple(groups)
        views = self._grad_views(groups)
        for i in active:
            agent = self.stack.agents[i]
            for g in groups:
                for j, (_, params) in enumerate(self.stack.groups[g]):
                    params[i].grad = views[g][j][i]
            for g in groups:
                if self.stack.clip_of[g] is not None:
                    torch.nn.utils.clip_grad_norm_(agent.param_groups[self.stack.clip_of[g]], self.grad_clip[i],
                                                   foreach=True)
            agent.optim.step()
            agent.optim.zero_grad(set_to_none=True)
            if target_update:
                agent.target_updater.step()
        self._zero()


class _FastSteps(_Steps):
    """The fast path of every agent taking a phase in one call of each private op (see the module doc).

    The same arithmetic as ``agents.fast_path`` on each agent's tensors, with as few calls as
    bit-identity allows (each measured equal to the per-agent call, ``tests/unit/test_stacking.py``):

    - clipping (``clip_grad_norms_``): each gradient's norm per agent is one
      ``torch.linalg.vector_norm`` over the rows of the stacked gradient, agent-major (the same
      reduction of the same contiguous row as ``_foreach_norm`` of the agent's slice), each
      network's norm one more over the ``(N, P)`` norms; the factor ``max_norm / (norm + 1e-6)``
      clamped at 1; one ``mul_`` per stacked gradient (an agent not taking the phase is scaled
      too, and never used);
    - Adam (``FusedAdamStep``): one ``_foreach_add_`` of the agents' step counts per group and one
      ``_fused_adam_`` per hyperparameter group over the agents' parameter views and moments, the
      lists cached per set of agents and groups. Not one ``_fused_adam_`` over the stacked
      parameters: its vectorised body and scalar tail round ``exp_avg_sq`` differently, and which
      elements fall in the tail depends on the tensor's size (measured);
    - the soft update (``FusedSoftUpdate``): one ``_foreach_lerp_`` over the stacked targets when
      every agent takes the step at one ``tau`` (elementwise: each slice as alone), else over the
      agents' views.

    An agent whose optimiser has no state yet for a phase's groups takes ``Adam.step`` once there
    (a separate run's ``FusedAdamStep`` of that phase does too).
    """

    def __init__(self, stack: AgentStack, grad_clip: Sequence[float]):
        super().__init__(stack, grad_clip)
        n = stack.n_agents
        # per agent, per group: (hyper, params, m, v, steps), once the agent's optimiser has its state
        self.adam: list[dict[int, tuple]] = [{} for _ in range(n)]
        self.short_steps = 0
        self.weights = [1.0 - float(a.target_updater.eps) for a in stack.agents]  # FusedSoftUpdate's lerp weight
        self.targets = [[stack.slice(t.data, i, stack.agent_dim(t)) for t, _ in stack.pairs] for i in range(n)]
        self.sources = [[stack.slice(s.data, i, stack.agent_dim(s)) for _, s in stack.pairs] for i in range(n)]
        self.stacked_targets = [t.data for t, _ in stack.pairs]
        self.stacked_sources = [s.data for _, s in stack.pairs]
        self.all_agents = tuple(range(n))
        self.calls: dict[tuple, tuple] = {}  # per (agents, groups): the fused Adam calls' lists
        device = stack.device
        self.max_norm = torch.tensor(self.grad_clip, device=device).view(n, 1)  # (N, 1), per agent
        self.one_clip = len(set(self.grad_clip)) == 1
        # Every agent's Adam step counts, per group one row per agent: each agent's ``state["step"]``
        # views its entry once it has one, so one ``add_`` counts every agent's step (an exact +1, as alone)
        self.step_counts = [torch.zeros(n, len(entries), device=device) for entries in stack.groups]

    def _gather(self, i: int, g: int) -> tuple | None:
        optim = self.stack.agents[i].optim
        if not optim.defaults.get("fused") or any(
                group["amsgrad"] or group["maximize"] or group.get("decoupled_weight_decay")
                or isinstance(group["lr"], torch.Tensor) for group in optim.param_groups):
            return None
        params = [params[i] for _, params in self.stack.groups[g]]
        states = [optim.state.get(p) for p in params]
        if not all(states):
            return None
        for state in states:
            step = state["step"]
            if step.dim() or step.dtype != self.step_counts[g].dtype or step.device != self.step_counts[g].device:
                return None
        for k, state in enumerate(states):  # its step counts become views of its row of step_counts
            self.step_counts[g][i, k] = state["step"]
            state["step"] = self.step_counts[g][i, k]
        group = optim.param_groups[g]
        hyper = (g, group["lr"], *group["betas"], group["weight_decay"], group["eps"])
        return hyper, params, [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states], \
            [s["step"] for s in states]

    def _calls(self, active: tuple[int, ...], groups: tuple[int, ...]) -> tuple:
        """The fused Adam calls of ``active`` on ``groups`` (all with state): per hyperparameter group,
        its lists and where each gradient sits (``(g, j, i)``: group, parameter, agent); and per
        group the rows of ``step_counts`` to count (None: all)."""
        calls = self.calls.get((active, groups))
        if calls is None:
            by_hyper: dict[tuple, list[list]] = {}
            for i in active:
                for g in groups:
                    hyper, params, m, v, steps = self.adam[i][g]
                    lists = by_hyper.setdefault(hyper, [[], [], [], [], []])
                    for acc, items in zip(lists, (params, [(g, j, i) for j in range(len(params))], m, v, steps),
                                          strict=True):
                        acc += items
            rows = None if active == self.all_agents else torch.tensor(active, device=self.step_counts[0].device)
            calls = ([(hyper, *lists) for hyper, lists in by_hyper.items()], rows)
            self.calls[(active, groups)] = calls
        return calls

    @torch.no_grad()
    def step(self, active: list[int], groups: tuple[int, ...] | None = None, target_update: bool = True) -> None:
        groups = self.all_groups if groups is None else tuple(groups)
        active = tuple(active)
        if not active:
            self._zero()
            return
        self._clip(groups)
        views = self._grad_views(groups)
        stepped = active
        for i in active:
            if all(g in self.adam[i] for g in groups):
                continue
            gathered = {g: self._gather(i, g) for g in groups}
            if any(v is None for v in gathered.values()):  # no state yet (or a feature the fused call lacks)
                self._adam_step(i, groups, views)
                gathered = {g: self._gather(i, g) for g in groups}
                active = tuple(j for j in active if j != i)
            self.adam[i].update({g: v for g, v in gathered.items() if v is not None})
        if active:
            calls, rows = self._calls(active, groups)
            for g in groups:
                counts = self.step_counts[g]
                if rows is None:
                    counts.add_(1)
                else:
                    counts.index_add_(0, rows, torch.ones(len(active), counts.shape[1], device=counts.device))
            for (_, lr, beta1, beta2, weight_decay, eps), params, where, m, v, state_steps in calls:
                grads = [views[g][j][i] for g, j, i in where]
                torch._fused_adam_(params, grads, m, v, [], state_steps, amsgrad=False, lr=lr, beta1=beta1,
                                   beta2=beta2, weight_decay=weight_decay, eps=eps, maximize=False, grad_scale=None,
                                   found_inf=None)
            self.short_steps += 1
        self._zero()
        if target_update:
            self._soft_update(stepped)

    def _soft_update(self, stepped: tuple[int, ...]) -> None:
        if stepped == self.all_agents and len(set(self.weights)) == 1:
            torch._foreach_lerp_(self.stacked_targets, self.stacked_sources, self.weights[0])
            return
        by_weight: dict[float, tuple[list, list]] = {}
        for i in stepped:
            targets, sources = by_weight.setdefault(self.weights[i], ([], []))
            targets += self.targets[i]
            sources += self.sources[i]
        for weight, (targets, sources) in by_weight.items():
            torch._foreach_lerp_(targets, sources, weight)

    def _clip(self, groups: tuple[int, ...]) -> None:
        """``clip_grad_norms_`` of every agent's networks of ``groups``, on the stacked gradients."""
        n = self.stack.n_agents
        per_group = []
        # in the clipped groups' order of Agent.param_groups, as clip_grad_norms_ takes them
        for g in sorted((g for g in groups if self.stack.clip_of[g] is not None), key=lambda g: self.stack.clip_of[g]):
            grads = []
            for stacked, _ in self.stack.groups[g]:
                if stacked.grad is None:
                    raise RuntimeError("AgentStack: a stacked parameter got no gradient")
                grads.append((stacked.grad, self.stack.agent_dim(stacked)))
            per_group.append(grads)
        if not per_group:
            return
        # Each agent's gradient as one row (agent-major: contiguous, the agent's tensor as alone)
        norms = [torch.stack([torch.linalg.vector_norm(grad.movedim(dim, 0).flatten(1), 2.0, dim=1)
                              for grad, dim in grads], 1) for grads in per_group]  # per group (N, P)
        totals = torch.stack([torch.linalg.vector_norm(part, 2.0, dim=1) for part in norms], 1)  # (N, G)
        if self.one_clip:  # the separate run's expression: max_norm / (total + 1e-6)
            factors = torch.clamp(self.grad_clip[0] / (totals + 1e-6), max=1.0)
        else:  # Tensor.__rtruediv__ is reciprocal() * scalar; the same per agent
            factors = torch.clamp((totals + 1e-6).reciprocal() * self.max_norm, max=1.0)
        for k, grads in enumerate(per_group):
            scale = factors[:, k]
            for grad, dim in grads:
                shape = [1] * grad.dim()
                shape[dim] = n
                grad.mul_(scale.view(shape))

    def _adam_step(self, i: int, groups: tuple[int, ...], views) -> None:
        """Agent ``i``'s ``Adam.step`` on ``groups`` (its first there: it creates the state), on its
        gradient views."""
        agent = self.stack.agents[i]
        for g in groups:
            for j, (_, params) in enumerate(self.stack.groups[g]):
                params[i].grad = views[g][j][i]
        agent.optim.step()
        agent.optim.zero_grad(set_to_none=True)


# ------------------------------------------------------------------------------ collection
@contextlib.contextmanager
def drawing_from(generator: torch.Generator) -> Iterator[None]:
    """Make the global RNG of ``generator``'s device draw ``generator``'s stream, then put both back.

    A separate run draws its exploration noise (TorchRL's noise modules call ``torch.randn``) from
    the global RNG; one agent of a stack draws it from its own stream: its state goes into the
    default generator for the call and comes back out with what was drawn.
    """
    device = generator.device
    if device.type == "cpu":
        default = torch.default_generator
    else:
        default = torch.cuda.default_generators[device.index if device.index is not None else torch.cuda.current_device()]
    saved = default.get_state()
    default.set_state(generator.get_state())
    try:
        yield
    finally:
        generator.set_state(default.get_state())
        default.set_state(saved)


class AgentsPolicy(TensorDictModuleBase):
    """N agents' exploratory policies, each on its own slice of one batch and its own RNG stream.

    Agent ``i`` acts on rows ``[i E, (i + 1) E)`` through its own policy module (its actor, then
    its noise), exactly as its separate run's policy acts on its ``E`` envs: the same modules on
    the same shapes (a stacked actor would round differently in the vector tails of its
    activations), drawing noise from ``streams[i]`` (:func:`drawing_from`).
    """

    def __init__(self, policies: Sequence[nn.Module], streams: Sequence[torch.Generator], envs_per_agent: int):
        super().__init__()
        self.policies = nn.ModuleList(policies)
        self.streams = list(streams)
        self.envs_per_agent = int(envs_per_agent)
        self.in_keys = list(policies[0].in_keys)
        self.out_keys = list(dict.fromkeys(policies[0].out_keys))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        outs = []
        for policy, stream, part in zip(self.policies, self.streams, tensordict.split(self.envs_per_agent, 0),
                                        strict=True):
            with drawing_from(stream):
                outs.append(policy(part))
        for key in self.out_keys:
            tensordict.set(key, torch.cat([out.get(key) for out in outs]))
        return tensordict


def standalone_copy(module: nn.Module) -> nn.Module:
    """A deep copy of ``module`` whose parameters and buffers own their storage (not views).

    What a per-agent module is exported or saved from: a view would carry the whole stacked
    storage, every agent's parameters, into the file.
    """
    out = copy.deepcopy(module)
    with torch.no_grad():
        for t in (*out.parameters(), *out.buffers()):
            t.data = t.data.clone()
    return out
