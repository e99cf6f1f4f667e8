"""``policy.pt``: the trained actor as a deployable TorchScript controller (SPEC section 5).

The module maps a ``(..., 3)`` float tensor ``(y, e, int e)`` in physical units to the valve
command in % ``(..., 1)``, with the observation normalisation and the action scaling inside, so a
user needs nothing of this package to run it. It stores the agent's sample time as ``agent_dt``
and declares what it was trained with, as module attributes the evaluation reads
(``controllers.policy``):

- ``head``: ``tanh`` (the output tanh scaled to the action bounds) or ``linear`` (no output
  nonlinearity; the action is clipped to the bounds, as the env clips it, a no-op when unbounded);
- ``command_map``: ``affine`` (``u = 50 (a + 1)``) or ``identity`` (``u = a``, the action in %);
- ``obs_norm``: whether ``loc``/``scale`` normalise the observation (false: they are 0 and 1);
- ``error_integral``: ``continuous`` or ``euler``, the ``int e`` the policy must be fed.

Files written before these attributes existed are the paper's reading: ``tanh``, ``affine``,
normalised, ``continuous`` (``controllers.policy.declared``).
"""

from __future__ import annotations

import copy
import io
import warnings
from pathlib import Path

import torch
from torch import nn

from valve_torchrl.io import atomic_write_bytes

__all__ = ["ExportedPolicy", "export_face", "export_policy", "exported_module"]

#: What a checkpoint signature written before the author-code reading implied.
_FACE_DEFAULTS = {"actor_head": "tanh", "command_map": "affine", "obs_norm": True, "error_integral": "continuous"}


def export_face(signature: dict) -> dict:
    """The export face's keywords (``loc``, ``scale``, ``bounds`` and the declarations) from a
    training signature (``training.stage.network_signature``), for :func:`exported_module`."""
    sig = {**_FACE_DEFAULTS, **signature}
    return {"loc": sig["obs_loc"], "scale": sig["obs_scale"], "bounds": (float(sig["action_low"]), float(sig["action_high"])),
            "head": sig["actor_head"], "command_map": sig["command_map"], "obs_norm": bool(sig["obs_norm"]),
            "error_integral": sig["error_integral"]}


class ExportedPolicy(nn.Module):
    """``u = map(head(mlp((obs - loc) / scale)))`` (module docstring); the paper's reading is
    ``u = 50 (a + 1)``, ``a = low + (high - low) (tanh(mlp((obs - loc) / scale)) + 1) / 2``."""

    def __init__(self, mlp: nn.Sequential, loc, scale, low, high, agent_dt: float, head: str = "tanh",
                 command_map: str = "affine", obs_norm: bool = True, error_integral: str = "continuous"):
        super().__init__()
        self.mlp = mlp
        self.register_buffer("loc", torch.as_tensor(loc, dtype=torch.float32).clone())
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32).clone())
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32).reshape(-1).clone())
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32).reshape(-1).clone())
        self.agent_dt = float(agent_dt)  # s; TorchScript keeps it as a module attribute
        self.head = str(head)
        self.command_map = str(command_map)
        self.obs_norm = bool(obs_norm)
        self.error_integral = str(error_integral)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        a = self.mlp((obs - self.loc) / self.scale)
        if self.head == "tanh":
            a = torch.tanh(a)
            a = self.low + (self.high - self.low) * (a + 1.0) / 2.0
        else:
            a = torch.clamp(a, self.low, self.high)  # the env's clip to a bounded spec
        if self.command_map == "affine":
            return 50.0 * (a + 1.0)
        return a


def exported_module(actor, loc, scale, action_spec, agent_dt: float, *, head: str = "tanh",
                    command_map: str = "affine", obs_norm: bool = True,
                    error_integral: str = "continuous", bounds: tuple[float, float] | None = None) -> ExportedPolicy:
    """A detached copy of the actor's MLP behind the export face (a plain, scriptable module).

    ``bounds`` are the action bounds to clamp or scale to (``envs.commands.CommandMap.export_bounds``;
    ``-inf, inf`` for an unbounded spec); None reads them from the bounded ``action_spec``.
    """
    mlp = actor[0].module  # TensorDictModule(MLP) before the output head
    plain = nn.Sequential(*(copy.deepcopy(layer) for layer in mlp)).cpu().eval()
    for p in plain.parameters():
        p.requires_grad_(False)
    low, high = (action_spec.space.low, action_spec.space.high) if bounds is None else bounds
    return ExportedPolicy(plain, loc, scale, low, high, agent_dt, head=head, command_map=command_map,
                          obs_norm=obs_norm, error_integral=error_integral)


def export_policy(actor, loc, scale, action_spec, agent_dt: float, path: str | Path, **declared) -> Path:
    """Script the actor and write ``policy.pt`` atomically (``declared``: see :func:`exported_module`)."""
    with warnings.catch_warnings():
        # torch 2.13 deprecates TorchScript for torch.export; SPEC's policy.pt is TorchScript.
        warnings.filterwarnings("ignore", message=".*torch.jit.*deprecated", category=DeprecationWarning)
        scripted = torch.jit.script(exported_module(actor, loc, scale, action_spec, agent_dt, **declared))
        buf = io.BytesIO()
        torch.jit.save(scripted, buf)
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)
