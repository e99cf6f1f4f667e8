"""Simple controllers and the error integrator shared by the RL observation and the RL policy."""

from __future__ import annotations

import numpy as np
import torch

from valve_torchrl.plant.loop import Controller
from valve_torchrl.plant.lti import ContinuousLTI

__all__ = ["ERROR_INTEGRATOR", "HeldCommand", "OpenLoop"]

# d(int e)/dt = e: the observation's error integral, run every simulator step (Simulink's
# continuous Integrator block in the paper's observation subsystem), sampled by the agent.
ERROR_INTEGRATOR = ContinuousLTI(A=np.zeros((1, 1)), B=np.ones(1), C=np.ones(1))


class OpenLoop(Controller):
    """A constant valve command ``u`` (%), whatever the flow (``controller=open_loop``)."""

    def __init__(self, u: float, dt: float):
        self.u_const, self.dt = float(u), float(dt)

    def initial_state(self, r0, y0, u0):
        return torch.zeros(r0.shape[0], 0, dtype=r0.dtype, device=r0.device)

    def output(self, c, r_seen, y_meas):
        return torch.full_like(r_seen, self.u_const)


class HeldCommand(Controller):
    """The RL agent's side of the env: a command set from outside and held for ``dt``.

    Its pre-filter is the error integrator, so the env reads ``int e dt`` from the loop state.
    """

    prefilter = ERROR_INTEGRATOR

    def __init__(self, dt: float):
        self.dt = float(dt)
        self.command: torch.Tensor | None = None  # (B,), %

    def initial_state(self, r0, y0, u0):
        return torch.zeros(r0.shape[0], 1, dtype=r0.dtype, device=r0.device)

    def output(self, c, r_seen, y_meas):
        return self.command[:, None].expand_as(r_seen)
