"""A trained RL policy behind the loop's controller face (``controller=ddpg policy=PATH``).

``policy.pt`` is a TorchScript module mapping ``(y, e, int e)`` in physical units, shape
``(..., 3)``, to the valve command in %, shape ``(..., 1)`` (SPEC section 5). The loop feeds it
exactly what the training env observed: ``e`` against the reference the controller sees, and the
error integral run every simulator step (``ERROR_INTEGRATOR``), sampled every ``dt``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import torch

from valve_torchrl.controllers.base import ERROR_INTEGRATOR
from valve_torchrl.plant.loop import Controller

__all__ = ["PolicyController", "load_policy"]


def load_policy(path: str | Path) -> torch.jit.ScriptModule:
    """Load ``policy.pt``; a clear error when it is missing or not a TorchScript policy."""
    if path is None:
        raise FileNotFoundError("policy: controller=ddpg needs policy=PATH to a policy.pt")
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"policy: no policy file at {path}")
    try:
        with warnings.catch_warnings():
            # torch 2.13 deprecates TorchScript for torch.export; SPEC's policy.pt is TorchScript.
            warnings.filterwarnings("ignore", message=".*torch.jit.load.*deprecated", category=DeprecationWarning)
            module = torch.jit.load(str(path), map_location="cpu")
    except (RuntimeError, ValueError, OSError) as err:  # corrupt or truncated archives
        raise ValueError(f"policy: {path} is not a readable TorchScript policy ({err})") from None
    probe = module(torch.zeros(1, 3))
    if tuple(probe.shape) != (1, 1):
        raise ValueError(f"policy: {path} maps (1, 3) to {tuple(probe.shape)}, expected (1, 1)")
    return module


class PolicyController(Controller):
    """Evaluates a ``policy.pt`` at its sample instants; the command is held in between."""

    prefilter = ERROR_INTEGRATOR

    def __init__(self, module: torch.jit.ScriptModule, dt: float | None = None):
        self.module = module
        stored = getattr(module, "agent_dt", None)
        if dt is None and stored is None:
            raise ValueError("controller.dt: the policy file stores no sample time; set controller.dt")
        self.dt = float(dt if dt is not None else stored)
        self._device = None

    def initial_state(self, r0, y0, u0):
        return torch.zeros(r0.shape[0], 1, dtype=r0.dtype, device=r0.device)

    def output(self, c, r_seen, y_meas):
        if self._device != r_seen.device:
            self.module = self.module.to(r_seen.device)
            self._device = r_seen.device
        obs = torch.stack([y_meas, r_seen - y_meas, c[..., 0]], -1).to(torch.float32)
        with torch.no_grad():
            u = self.module(obs)[..., 0]
        return u.to(r_seen.dtype)
