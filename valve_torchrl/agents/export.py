"""``policy.pt``: the trained actor as a deployable TorchScript controller (SPEC section 5).

The module maps a ``(..., 3)`` float tensor ``(y, e, int e)`` in physical units to the valve
command in % ``(..., 1)``, with the observation normalisation and the action scaling inside, so a
user needs nothing of this package to run it. It stores the agent's sample time as ``agent_dt``.

Every algorithm exports its actor's deterministic action through the same face: DDPG's and
TD3's actor is deterministic (MLP, then the tanh head); SAC's ``ProbabilisticActor`` exports its
deterministic mode, the ``TanhNormal``'s ``deterministic_sample``: the ``loc`` half of the MLP's
output through TorchRL's safe tanh (``tanh`` clamped to ``1 - 1e-6`` in float32), then mapped to
the bounds (``deterministic_body``).
"""

from __future__ import annotations

import copy
import io
import warnings
from pathlib import Path

import torch
from torch import nn

from valve_torchrl.io import atomic_write_bytes

__all__ = ["ExportedPolicy", "deterministic_body", "export_policy", "exported_module"]


class ExportedPolicy(nn.Module):
    """``u = 50 (a + 1)``, ``a = low + (high - low) (tanh(mlp((obs - loc) / scale)) + 1) / 2``.

    ``tanh_limit < 1`` clamps the tanh to ``[-tanh_limit, tanh_limit]`` (SAC's safe tanh).
    """

    def __init__(self, mlp: nn.Sequential, loc, scale, low, high, agent_dt: float, tanh_limit: float = 1.0):
        super().__init__()
        self.mlp = mlp
        self.register_buffer("loc", torch.as_tensor(loc, dtype=torch.float32).clone())
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32).clone())
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32).reshape(-1).clone())
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32).reshape(-1).clone())
        self.agent_dt = float(agent_dt)  # s; TorchScript keeps it as a module attribute
        self.tanh_limit = float(tanh_limit)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        a = torch.tanh(self.mlp((obs - self.loc) / self.scale))
        if self.tanh_limit < 1.0:
            a = a.clamp(-self.tanh_limit, self.tanh_limit)
        a = self.low + (self.high - self.low) * (a + 1.0) / 2.0
        return 50.0 * (a + 1.0)


class _Loc(nn.Module):
    """The first ``n`` outputs: the ``loc`` half of ``NormalParamExtractor``'s input (its ``chunk(2, -1)``)."""

    def __init__(self, n: int):
        super().__init__()
        self.n = int(n)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[..., : self.n]


def deterministic_body(actor) -> tuple[list[nn.Module], float]:
    """The layers of the actor's deterministic path before its output tanh, and the tanh's limit.

    A ``ProbabilisticActor`` (SAC: MLP, ``NormalParamExtractor``, ``TanhNormal`` without
    ``tanh_loc``) gives its MLP and the ``loc`` half of its output, with the safe tanh's limit;
    any other actor (DDPG, TD3: ``TensorDictModule(MLP)``, then the tanh head) its MLP, limit 1.
    """
    from torchrl.modules import ProbabilisticActor

    if isinstance(actor, ProbabilisticActor):
        mlp, extractor = actor[0].module  # TensorDictModule(Sequential(MLP, NormalParamExtractor))
        del extractor  # its scale is not part of the deterministic action
        n_out = mlp[-1].out_features
        return [*mlp, _Loc(n_out // 2)], 1.0 - torch.finfo(torch.float32).resolution
    return list(actor[0].module), 1.0  # TensorDictModule(MLP) before the TanhModule


def exported_module(actor, loc, scale, action_spec, agent_dt: float) -> ExportedPolicy:
    """A detached copy of the actor's deterministic path behind the export face (a plain, scriptable module)."""
    layers, tanh_limit = deterministic_body(actor)
    plain = nn.Sequential(*(copy.deepcopy(layer) for layer in layers)).cpu().eval()
    for p in plain.parameters():
        p.requires_grad_(False)
    return ExportedPolicy(plain, loc, scale, action_spec.space.low, action_spec.space.high, agent_dt, tanh_limit)


def export_policy(actor, loc, scale, action_spec, agent_dt: float, path: str | Path) -> Path:
    """Script the actor and write ``policy.pt`` atomically."""
    with warnings.catch_warnings():
        # torch 2.13 deprecates TorchScript for torch.export; SPEC's policy.pt is TorchScript.
        warnings.filterwarnings("ignore", message=".*torch.jit.*deprecated", category=DeprecationWarning)
        scripted = torch.jit.script(exported_module(actor, loc, scale, action_spec, agent_dt))
        buf = io.BytesIO()
        torch.jit.save(scripted, buf)
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)
