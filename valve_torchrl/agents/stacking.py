"""N agents of one algorithm as one: stacked parameters, one batched loss, per-agent state.

:func:`stack_agents` takes N agents that ``make_agent`` built, each from its own seed exactly as
a separate run builds it, and returns an :class:`AgentStack`:

- every ``nn.Linear`` of the agents' networks (``Agent.networks``) becomes one
  :class:`AgentLinear`, whose ``weight`` and ``bias`` carry a leading agent dimension
  ``(N, ...)``, and the algorithm's own loss (``Agent.loss_factory``: ``DDPGLoss`` today, any
  TorchRL loss of an ``ALGORITHMS`` builder tomorrow) is built once over the stacked networks,
  with ``reduction="none"``: it reads a batch of shape ``(N, B)``;
- each agent's own parameters and target parameters become views of the stacked tensors
  (``p.data = stacked[i]``), so every per-agent object stays what a separate run has: its actor
  (collection, validation, export), its loss module's ``state_dict`` (its checkpoint), its
  ``torch.optim.Adam`` (its own moments and step counts), its exploration module;
- :func:`make_agents_update` is one (compiled) forward and backward for all N agents. The loss
  of each agent is the mean over its own batch and the objective is their sum, so the gradient
  that reaches agent ``i``'s parameters is exactly its own loss's. Then, per agent: its
  gradients clipped by its own norm per network (MATLAB's ``GradientThreshold`` applies to each
  agent's gradient), its Adam step, its soft target update. An agent with no update left in a
  block (``active`` false: a separate run would have stored fewer frames and so do fewer
  updates) keeps its parameters, targets and Adam state exactly.

**Equivalence with separate runs.** With ``matmul="per_agent"`` (``train.agents_matmul``, the
default) every matrix product is the one a separate run computes: ``F.linear`` on the agent's
own ``(B, in)`` slice and its own weight, the same ATen op on operands of the same shape and
layout; every other op is elementwise, or a reduction over the agent's own rows. An agent of a
stacked run is then bit-identical to its separate run (tested, compiled and eager). With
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
counts in one ``(N, P)`` tensor (one ``add_``), one ``torch._fused_adam_`` per parameter group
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
from valve_torchrl.agents.caps import CAPS_PERTURBED_KEY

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


class AgentStack:
    """N agents behind one batched loss (see the module doc); build it with :func:`stack_agents`.

    Attributes
    ----------
    agents : list of Agent
        The per-agent objects (actor, policy, noise, optimiser, loss module), on views.
    loss : nn.Module
        The algorithm's loss over the stacked networks, ``reduction="none"``.
    groups : list of list of (torch.Tensor, list of torch.Tensor)
        Per parameter group (network) of the agents, in the group's order: each stacked
        parameter with a gradient, and the N agents' parameters that view it.
    pairs : list of (torch.Tensor, torch.Tensor)
        Stacked (target, source) pairs of the soft target update.
    """

    def __init__(self, agents: Sequence[Agent], matmul: str = "per_agent"):
        first = agents[0]
        if first.loss_factory is None or not first.networks:
            raise ValueError(f"algo.name: the {type(first.loss).__name__} agent declares no networks or "
                             "loss_factory, so it cannot be stacked over agents")
        self.agents, self.matmul = list(agents), matmul
        self.loss_names, self.in_keys, self.fast_path = first.loss_names, first.in_keys, first.fast_path
        stacked = {role: stack_networks([a.networks[role] for a in self.agents], matmul) for role in first.networks}
        self.loss, _ = first.loss_factory(stacked, reduction="none")
        #: The terms added to the loss's outputs (CAPS), per agent, or None
        self.terms = first.terms_factory(stacked) if first.terms_factory is not None else None
        self._bind(agents)

    @property
    def draws_noise(self) -> bool:
        """Whether the update draws random numbers (CAPS's spatial term): from each agent's stream."""
        return self.terms is not None and getattr(self.terms, "lambda_s", 0.0) > 0

    @property
    def n_agents(self) -> int:
        return len(self.agents)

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
            if tuple(t.shape) == (n, *mine[0].shape):  # stacked: each agent views its slice
                with torch.no_grad():
                    for i, m in enumerate(mine):
                        if m.data_ptr() != t.data[i].data_ptr():  # a target, cloned by the loss: copy, then view
                            t.data[i].copy_(m)
                            m.data = t.data[i]
                self.key_of[id(t)] = key
            elif tuple(t.shape) != tuple(mine[0].shape):
                raise ValueError(f"AgentStack: {key} is {tuple(t.shape)} stacked, {tuple(mine[0].shape)} per agent")
        stacked_by_key = {k: big[k] for k in big if id(big[k]) in self.key_of}
        # Parameter groups, in each agent's group order (the clipping norm sums in that order)
        key_by_agent_param = {id(v): k for k, v in per_agent[0].items()}
        self.groups = []
        for g, group in enumerate(agents[0].param_groups):
            entries = []
            for j, p in enumerate(group):
                key = key_by_agent_param.get(id(p))
                if key in stacked_by_key and stacked_by_key[key].requires_grad:
                    entries.append((stacked_by_key[key], [a.param_groups[g][j] for a in agents]))
            self.groups.append(entries)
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
                       streams: Sequence[torch.Generator] | None = None) -> Callable:
    """One gradient update of all agents of ``stack`` on a batch of shape ``(N, B)``.

    The returned ``update(active, *tensors)`` takes ``active``, an ``(N,)`` bool tensor, or the
    active agents' indices in ascending order (or None: all), and the tensors of ``stack.in_keys``, each ``(N, B, ...)``; it returns, per name of
    ``stack.loss_names``, the ``(N,)`` detached per-agent losses (an inactive agent's entry is
    what its padding batch gives: ignore it). ``grad_clip`` holds each agent's clipping
    threshold. ``streams`` (one ``torch.Generator`` per agent) is required when the update draws
    random numbers (``stack.draws_noise``: CAPS's spatial term): each active agent draws its own
    from its stream, as its separate run draws them from the global RNG at that update (with
    ``compile``, through a compiled ``randn_like``: Inductor's generator, as the separate run's
    compiled loss draws them). Build it after any restore.
    """
    names, keys, loss, terms = stack.loss_names, stack.in_keys, stack.loss, stack.terms
    noisy = stack.draws_noise
    if noisy and (streams is None or len(streams) != stack.n_agents):
        raise ValueError(f"make_agents_update: agent.caps.lambda_s > 0 draws noise per agent: {stack.n_agents} "
                         "streams are needed")

    def forward(*tensors):
        td = TensorDict(dict(zip(keys, tensors[:len(keys)], strict=True)), batch_size=tensors[0].shape[:2])
        out = loss(td)
        if terms is not None:
            if noisy:
                td.set(CAPS_PERTURBED_KEY, tensors[len(keys)])
            out = {**dict(out.items()), **terms(td)}
        # Each agent's loss is the mean over its own batch, as in a separate run; their sum is
        # the objective, so each agent's parameters get exactly their own loss's gradient.
        per_agent = [out[name] if out[name].dim() == 1 else out[name].flatten(1).mean(-1) for name in names]
        total = per_agent[0]
        for term in per_agent[1:]:
            total = total + term
        return (total.sum(), *(term.detach() for term in per_agent))

    fwd = compiled(forward, compile, tensor_guards=stack.fast_path)
    stepper = (_FastSteps if stack.fast_path else _PublicSteps)(stack, grad_clip)
    draw = compiled(terms.perturb, compile, tensor_guards=stack.fast_path) if noisy else None

    def update(active: torch.Tensor | Sequence[int] | None, *tensors: torch.Tensor) -> tuple[torch.Tensor, ...]:
        if active is None:
            who = list(range(stack.n_agents))
        elif isinstance(active, torch.Tensor):
            who = active.nonzero().flatten().tolist()
        else:  # the active agents' indices, ascending (no device sync)
            who = list(active)
        if noisy:  # each active agent's draws from its own stream, in its separate run's order
            obs = tensors[0]
            perturbed = obs.clone()
            for i in who:
                with drawing_from(streams[i]):
                    perturbed[i] = draw(obs[i])
            tensors = (*tensors, perturbed)
        total, *losses = fwd(*tensors)
        total.backward()
        stepper.step(who)
        return tuple(losses)

    update.stepper = stepper
    return update


class _Steps:
    """After the backward: per active agent, clip, Adam step, zero the gradients, soft update."""

    def __init__(self, stack: AgentStack, grad_clip: Sequence[float]):
        if len(grad_clip) != stack.n_agents:
            raise ValueError(f"grad_clip: {len(grad_clip)} thresholds for {stack.n_agents} agents")
        self.stack, self.grad_clip = stack, [float(c) for c in grad_clip]

    def _grad_views(self) -> list[list[list[torch.Tensor]]]:
        """``views[g][j][i]``: agent ``i``'s gradient of parameter ``j`` of group ``g``."""
        out = []
        for entries in self.stack.groups:
            group = []
            for stacked, _ in entries:
                if stacked.grad is None:
                    raise RuntimeError("AgentStack: a stacked parameter got no gradient")
                group.append(stacked.grad.unbind(0))
            out.append(group)
        return out

    def _zero(self) -> None:
        for entries in self.stack.groups:
            for stacked, _ in entries:
                stacked.grad = None


class _PublicSteps(_Steps):
    """Each active agent alone, through the public calls a separate run's public path makes."""

    def step(self, active: list[int]) -> None:
        views = self._grad_views()
        for i in active:
            agent = self.stack.agents[i]
            for g, entries in enumerate(self.stack.groups):
                for j, (_, params) in enumerate(entries):
                    params[i].grad = views[g][j][i]
            for group in agent.param_groups:
                torch.nn.utils.clip_grad_norm_(group, self.grad_clip[i], foreach=True)
            agent.optim.step()
            agent.optim.zero_grad(set_to_none=True)
            agent.target_updater.step()
        self._zero()


class _FastSteps(_Steps):
    """The fast path of every active agent in one call of each private op (see the module doc).

    The same arithmetic as ``agents.fast_path`` on each agent's tensors, with as few calls as
    bit-identity allows (each measured equal to the per-agent call, ``tests/unit/test_stacking.py``):

    - clipping (``clip_grad_norms_``): each gradient's norm per agent is one
      ``torch.linalg.vector_norm`` over the rows of the stacked gradient (the same reduction of
      the same contiguous row as ``_foreach_norm`` of the agent's slice), each network's norm one
      more over the ``(N, P)`` norms; the factor ``max_norm / (norm + 1e-6)`` clamped at 1; one
      ``mul_`` per stacked gradient (an inactive agent's rows are scaled too, and never used);
    - Adam (``FusedAdamStep``): one ``_foreach_add_`` of every active agent's step counts and one
      ``_fused_adam_`` per hyperparameter group over every active agent's parameter views and
      moments, the lists cached per set of active agents. Not one ``_fused_adam_`` over the
      stacked parameters: its vectorised body and scalar tail round ``exp_avg_sq`` differently,
      and which elements fall in the tail depends on the tensor's size (measured);
    - the soft update (``FusedSoftUpdate``): one ``_foreach_lerp_`` over the stacked targets when
      every agent takes the step at one ``tau`` (elementwise: each slice as alone), else over the
      active agents' views.

    An agent whose optimiser has no state yet takes ``Adam.step`` once.
    """

    def __init__(self, stack: AgentStack, grad_clip: Sequence[float]):
        super().__init__(stack, grad_clip)
        n = stack.n_agents
        self.adam: list[list[tuple] | None] = [None] * n  # per agent, per group: (hyper, params, m, v, steps)
        self.short_steps = 0
        self.weights = [1.0 - float(a.target_updater.eps) for a in stack.agents]  # FusedSoftUpdate's lerp weight
        self.targets = [[t.data[i] for t, _ in stack.pairs] for i in range(n)]
        self.sources = [[s.data[i] for _, s in stack.pairs] for i in range(n)]
        self.stacked_targets = [t.data for t, _ in stack.pairs]
        self.stacked_sources = [s.data for _, s in stack.pairs]
        self.all_agents = tuple(range(n))
        self.calls: dict[tuple[int, ...], list[tuple]] = {}  # per active set: the fused Adam calls' lists
        self.stacked_grads = [stacked for entries in stack.groups for stacked, _ in entries]
        self.group_sizes = [len(entries) for entries in stack.groups]
        device = stack.groups[0][0][0].device
        self.max_norm = torch.tensor(self.grad_clip, device=device).view(n, 1)  # (N, 1), per agent
        self.one_clip = len(set(self.grad_clip)) == 1
        # Every agent's Adam step counts, one row per agent: each agent's ``state["step"]`` views its
        # entry once it has one, so one ``add_`` counts every agent's step (an exact +1, as alone)
        self.step_counts = torch.zeros(n, sum(self.group_sizes), device=device)
        self.counted = [False] * n

    def _gather(self, i: int) -> list[tuple] | None:
        optim = self.stack.agents[i].optim
        if not optim.defaults.get("fused") or any(
                g["amsgrad"] or g["maximize"] or g.get("decoupled_weight_decay") or isinstance(g["lr"], torch.Tensor)
                for g in optim.param_groups):
            return None
        out = []
        for g, entries in enumerate(self.stack.groups):
            params = [params[i] for _, params in entries]
            states = [optim.state.get(p) for p in params]
            if not all(states):
                return None
            group = optim.param_groups[g]
            hyper = (g, group["lr"], *group["betas"], group["weight_decay"], group["eps"])
            out.append((hyper, params, [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states], states))
        k = 0
        for _, _, _, _, states in out:  # its step counts become views of its row of step_counts
            for state in states:
                step = state["step"]
                if step.dim() or step.dtype != self.step_counts.dtype or step.device != self.step_counts.device:
                    return None
                self.step_counts[i, k] = step
                state["step"] = self.step_counts[i, k]
                k += 1
        self.counted[i] = True
        return [(hyper, params, m, v, [s["step"] for s in states]) for hyper, params, m, v, states in out]

    def _calls(self, active: tuple[int, ...]) -> list[tuple]:
        """The fused Adam calls of ``active`` (all with state): per hyperparameter group, its lists
        and where each gradient sits (``(g, j, i)``: group, parameter, agent)."""
        calls = self.calls.get(active)
        if calls is None:
            by_hyper: dict[tuple, list[list]] = {}
            for i in active:
                for g, (hyper, params, m, v, steps) in enumerate(self.adam[i]):
                    lists = by_hyper.setdefault(hyper, [[], [], [], [], []])
                    for acc, items in zip(lists, (params, [(g, j, i) for j in range(len(params))], m, v, steps),
                                          strict=True):
                        acc += items
            calls = [(hyper, *lists) for hyper, lists in by_hyper.items()]
            rows = None if active == self.all_agents else torch.tensor(active, device=self.step_counts.device)
            self.calls[active] = calls = (calls, rows)
        return calls

    @torch.no_grad()
    def step(self, active: list[int]) -> None:
        active = tuple(active)
        if not active:
            self._zero()
            return
        self._clip()
        views = self._grad_views()
        fresh = [i for i in active if self.adam[i] is None]
        for i in fresh:
            self.adam[i] = self._gather(i)
            if self.adam[i] is None:  # no state yet (or a feature the fused call lacks): Adam.step
                self._adam_step(i, views)
                self.adam[i] = self._gather(i)
                active = tuple(j for j in active if j != i)
        if active:
            calls, rows = self._calls(active)
            if rows is None:
                self.step_counts.add_(1)
            else:
                self.step_counts.index_add_(0, rows, torch.ones(len(active), self.step_counts.shape[1],
                                                                device=self.step_counts.device))
            for (_, lr, beta1, beta2, weight_decay, eps), params, where, m, v, state_steps in calls:
                grads = [views[g][j][i] for g, j, i in where]
                torch._fused_adam_(params, grads, m, v, [], state_steps, amsgrad=False, lr=lr, beta1=beta1,
                                   beta2=beta2, weight_decay=weight_decay, eps=eps, maximize=False, grad_scale=None,
                                   found_inf=None)
            self.short_steps += 1
        self._zero()
        self._soft_update(tuple(i for i in range(self.stack.n_agents) if i in set(active) or i in fresh))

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

    def _clip(self) -> None:
        """``clip_grad_norms_`` of every agent's networks, on the stacked gradients."""
        grads = []
        for stacked in self.stacked_grads:
            if stacked.grad is None:
                raise RuntimeError("AgentStack: a stacked parameter got no gradient")
            grads.append(stacked.grad)
        norms = torch.stack([torch.linalg.vector_norm(g.flatten(1), 2.0, dim=1) for g in grads], 1)  # (N, P)
        totals = torch.stack([torch.linalg.vector_norm(part, 2.0, dim=1)
                              for part in torch.split(norms, self.group_sizes, 1)], 1)  # (N, G)
        if self.one_clip:  # the separate run's expression: max_norm / (total + 1e-6)
            factors = torch.clamp(self.grad_clip[0] / (totals + 1e-6), max=1.0)
        else:  # Tensor.__rtruediv__ is reciprocal() * scalar; the same per agent
            factors = torch.clamp((totals + 1e-6).reciprocal() * self.max_norm, max=1.0)
        k = 0
        for g, size in enumerate(self.group_sizes):
            scale = factors[:, g]
            for grad in grads[k:k + size]:
                grad.mul_(scale.view(-1, *([1] * (grad.dim() - 1))))
            k += size

    def _adam_step(self, i: int, views) -> None:
        """Agent ``i``'s ``Adam.step`` (its first: it creates the state), on its gradient views."""
        agent = self.stack.agents[i]
        for g, entries in enumerate(self.stack.groups):
            for j, (_, params) in enumerate(entries):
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
