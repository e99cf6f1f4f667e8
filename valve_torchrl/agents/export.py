"""``policy.pt``: the trained actor as a deployable TorchScript controller (SPEC section 5).

The module maps a ``(..., 3)`` float tensor ``(y, e, int e)`` in physical units to the valve
command in % ``(..., 1)``, with the observation normalisation and the action scaling inside, so a
user needs nothing of this package to run it. It stores the agent's sample time as ``agent_dt``.

With another ``obs=`` or ``action=`` it declares them as attributes (``controllers.policy_io``):
its input is ``(..., width)``, the entries ``obs_keys`` in order, and its output ``p = gain (a +
shift)`` % is the action map's first part (``controllers.actions``): the command itself for
``action=absolute``, the command's increment (``incremental``) or the residual added to the
declared PI (``residual_pi``) otherwise.
"""

from __future__ import annotations

import copy
import io
import warnings
from pathlib import Path

import torch
from torch import nn

from valve_torchrl.controllers.policy_io import PolicyIO
from valve_torchrl.io import atomic_write_bytes

__all__ = ["ExportedPolicy", "export_policy", "exported_module"]


class ExportedPolicy(nn.Module):
    """``p = gain (a + shift)``, ``a = low + (high - low) (tanh(mlp((obs - loc) / scale)) + 1) / 2``.

    ``gain, shift = 50, 1`` for ``action=absolute`` (``u = 50 (a + 1)``, SPEC), ``delta_max, 0``
    for the other kinds; ``io``'s attributes are set on the module (TorchScript keeps them).
    """

    def __init__(self, mlp: nn.Sequential, loc, scale, low, high, agent_dt: float, io: PolicyIO | None = None):
        super().__init__()
        io = io or PolicyIO()
        self.mlp = mlp
        self.register_buffer("loc", torch.as_tensor(loc, dtype=torch.float32).clone())
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32).clone())
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32).reshape(-1).clone())
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32).reshape(-1).clone())
        self.agent_dt = float(agent_dt)  # s; TorchScript keeps it as a module attribute
        amap = io.action_map()
        self.u_gain, self.u_shift = float(amap.gain), float(amap.shift)  # % per action unit, action units
        for name, value in io.attributes().items():
            setattr(self, name, value)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        a = torch.tanh(self.mlp((obs - self.loc) / self.scale))
        a = self.low + (self.high - self.low) * (a + 1.0) / 2.0
        return self.u_gain * (a + self.u_shift)


def exported_module(actor, loc, scale, action_spec, agent_dt: float, io: PolicyIO | None = None) -> ExportedPolicy:
    """A detached copy of the actor's MLP behind the export face (a plain, scriptable module).

    ``loc`` and ``scale`` are the observation's full normalisation (``PolicyIO.norm``); ``io``
    (default: the paper's) is declared on the module.
    """
    mlp = actor[0].module  # TensorDictModule(MLP) before the TanhModule
    plain = nn.Sequential(*(copy.deepcopy(layer) for layer in mlp)).cpu().eval()
    for p in plain.parameters():
        p.requires_grad_(False)
    return ExportedPolicy(plain, loc, scale, action_spec.space.low, action_spec.space.high, agent_dt, io)


def export_policy(actor, loc, scale, action_spec, agent_dt: float, path: str | Path,
                  policy_io: PolicyIO | None = None) -> Path:
    """Script the actor and write ``policy.pt`` atomically, declaring ``policy_io`` (default: the paper's)."""
    with warnings.catch_warnings():
        # torch 2.13 deprecates TorchScript for torch.export; SPEC's policy.pt is TorchScript.
        warnings.filterwarnings("ignore", message=".*torch.jit.*deprecated", category=DeprecationWarning)
        scripted = torch.jit.script(exported_module(actor, loc, scale, action_spec, agent_dt, policy_io))
        buf = io.BytesIO()
        torch.jit.save(scripted, buf)
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)
