"""The update's fast paths through private torch and TorchRL APIs, fenced (``agent.fast_path``).

Each fast path below has a public equivalent that gives the same numbers (tested bit for bit in
``tests/unit/test_fast_path.py``), and training takes the public one when ``agent.fast_path`` is
false or when this torch is not one the private-op tests were run on:

=================================  ============================================  ===========================
fast path                          private API                                   public fallback
=================================  ============================================  ===========================
``FusedAdamStep``                  ``torch._fused_adam_``, ``torch._foreach_add_``  ``Adam.step`` (fused=True)
``FusedSoftUpdate``                ``SoftUpdate._sources`` / ``_targets``,          ``SoftUpdate.step``
                                   ``torch._foreach_lerp_``
``clip_grad_norms_``               ``torch._foreach_norm`` / ``_foreach_mul_``      ``clip_grad_norm_`` per network
compiled loss, tensor guards only  ``torch.compiler.keep_tensor_guards_unsafe``   Dynamo's default guards
replay blocks                      (none: ``rb.sample`` of a whole block)          ``rb.sample`` per update
=================================  ============================================  ===========================

``TESTED_TORCH`` lists the torch releases (major.minor) on which those tests passed; a torch
upgrade must run them and add its release here, or training falls back to the public path with a
warning.
"""

from __future__ import annotations

import warnings

import torch
from torchrl.objectives import SoftUpdate

__all__ = ["TESTED_TORCH", "FusedAdamStep", "FusedSoftUpdate", "clip_grad_norms_", "fast_path_enabled"]

#: torch releases (major.minor) on which tests/unit/test_fast_path.py passed.
TESTED_TORCH = ("2.13",)


def _release(version: str) -> str:
    return ".".join(version.split("+")[0].split(".")[:2])


def fast_path_enabled(requested: bool, torch_version: str | None = None) -> bool:
    """Whether to take the fast paths: ``requested`` (``agent.fast_path``) on a tested torch.

    On a torch not in ``TESTED_TORCH`` a requested fast path is declined with a warning (the
    public path gives the same numbers, about 40 % slower; see the README's Performance section).
    """
    if not requested:
        return False
    release = _release(torch_version or torch.__version__)
    private = all(hasattr(torch, op) for op in ("_fused_adam_", "_foreach_lerp_", "_foreach_norm", "_foreach_mul_"))
    if release in TESTED_TORCH and private and hasattr(torch.compiler, "keep_tensor_guards_unsafe"):
        return True
    warnings.warn(f"agent.fast_path: torch {release} is not among the releases its private-op tests ran on "
                  f"{TESTED_TORCH}; training takes the public path (Adam.step, SoftUpdate, rb.sample). Run "
                  "tests/unit/test_fast_path.py and add the release to agents/fast_path.py:TESTED_TORCH.",
                  RuntimeWarning, stacklevel=2)
    return False


class FusedSoftUpdate(SoftUpdate):
    """``SoftUpdate`` with one fused ``torch._foreach_lerp_`` over all targets.

    TorchRL's ``SoftUpdate.step`` lerps each parameter in a Python loop (about 0.3 ms for the
    paper's networks); the math here is the same, ``target <- target + tau (source - target)``,
    in one call (about 0.02 ms). It reads ``SoftUpdate``'s private ``_sources``/``_targets``.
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

    ``groups`` (indices into ``optim.param_groups``) restricts it to the groups one phase of an
    update steps (TD3: the critic's on every update, the actor's on every ``policy_delay``-th):
    the short way then also requires that no parameter of the other groups has a gradient, which
    is when ``Adam.step`` (which skips parameters without one) would step exactly these groups.
    """

    def __init__(self, optim: torch.optim.Adam, groups: tuple[int, ...] | None = None):
        if not optim.defaults.get("fused"):
            raise ValueError("FusedAdamStep needs torch.optim.Adam(..., fused=True)")
        self.optim = optim
        self._indices = tuple(range(len(optim.param_groups))) if groups is None else tuple(groups)
        self._others = [p for i, g in enumerate(optim.param_groups) if i not in self._indices for p in g["params"]]
        self._groups: list[tuple[dict, list, list, list, list, list]] | None = None
        self.short_steps = 0  # steps taken the short way (for tests and diagnostics)
        self._supported = not any(g["amsgrad"] or g["maximize"] or g.get("decoupled_weight_decay")
                                  or isinstance(g["lr"], torch.Tensor) for g in optim.param_groups)

    def _gather(self) -> list[tuple[dict, list, list, list, list, list]] | None:
        """Per group: the parameters with state (and their state tensors), and those without."""
        groups = []
        for g in (self.optim.param_groups[i] for i in self._indices):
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
            for _, active, idle, *_ in self._groups) and all(p.grad is None for p in self._others)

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
