"""How an RL policy's action becomes the valve command (``action=``): one map for the env and the loop.

The actor outputs ``a`` (in [-1, 1] with the paper's tanh head). The map has two parts:

1. **the policy's output in %**, ``p = gain (a + shift)``: an affine map that ``policy.pt`` computes
   inside (``agents.export``), so its output is in valve-% units;
2. **the command** ``u`` from ``p``, at each sample instant:

=================  ==============================================  ================  ==========
``action.kind``    command                                         ``p``             memory
=================  ==============================================  ================  ==========
``absolute``       ``u = p`` (SPEC: the affine map to [0, 100] %)   ``50 (a + 1)``   none
``incremental``    ``u_t = clip(u_{t-1} + p)``                     ``delta_max a``   ``u_{t-1}``
``residual_pi``    ``u = clip(u_PI + p)``,                         ``delta_max a``   ``u_rest``
                   ``u_PI = u_rest + Kp e + Ki int e``
=================  ==============================================  ================  ==========

``clip`` is to the valve's travel [0, 100] %; ``delta_max`` is in % per agent step. ``absolute``
is not clipped here: the tanh bounds it and the valve clips its command (SPEC section 1).

**The residual's PI** (``action.tau_c``) is SIMC-tuned (``controllers.tuning.simc_pi``) from the
plant config's FOPTD model. It is sampled at the agent's instants, and its integral is the
observation's error integral, which the loop runs every simulator step: ``Kp e + Ki int e`` is
``controllers.pid.PID``'s law with ``Kd = 0`` at ``controller.dt = agent.dt``. The PID starts at
rest with its integral carrying the rest command; the observation's integral starts at 0, so the
rest command ``u_rest`` is the PI's offset (bumpless from rest, as the PID).

**At a reset** ``u_{t-1}`` and ``u_rest`` are the loop's command at rest (``LoopEngine.u``).

The training env (``envs.ValveEnv``) and ``controllers.policy.PolicyController`` both apply an
:class:`ActionMap` of the kind; ``policy.pt`` declares the kind, ``delta_max`` and the PI's gains
(``controllers.policy_io.PolicyIO``).

**With issue 14's readings** (``reading=``: ``agent.actor.head=linear``, ``env.command_map``):

- ``absolute``'s ``p(a)`` *is* the reading's command map (``envs.commands``): ``affine``,
  ``50 (clip(a, -1, 1) + 1)`` (this class's ``gain``, ``shift``); ``identity`` (the author's
  model), ``p = a``, the action being the command in % (and its action spec). ``ActionMap.pct``
  is the one seam: the env binds its ``CommandMap`` to it (``bind_command_map``; without one it
  is the affine map), and ``policy.pt`` computes the same map inside.
- ``incremental`` and ``residual_pi`` keep the affine map's action space, ``[-1, 1]``, clipped
  in ``pct``, whatever the actor head (a linear head's output is clipped as the affine map clips
  it), and ``p = delta_max a``; their command is clipped to the travel, so the valve reading
  (``valve.clip``) does not change them. With ``env.command_map=identity`` they are refused (a
  ``ConfigError`` naming ``action`` and ``env.command_map``, ``envs.commands.check_action_map``):
  that map makes the action an absolute command, which is ``action=absolute``.
"""

from __future__ import annotations

import math

import torch

from valve_torchrl.plant.valve import TRAVEL_MAX, TRAVEL_MIN
from valve_torchrl.registry import ConfigError, Registry

__all__ = ["ACTIONS", "ActionMap", "Incremental", "ResidualPI", "make_action_map"]

#: ``action.kind`` -> its ``ActionMap`` class.
ACTIONS: Registry[type[ActionMap]] = Registry("action.kind")


def _col(v: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """A per-env ``(B,)`` value broadcast to ``like`` (``(B,)`` or ``(B, K)``)."""
    return v.view(v.shape[0], *([1] * (like.dim() - 1))).expand_as(like)


@ACTIONS.register("absolute")
class ActionMap:
    """``u = 50 (a + 1)``: the paper's affine map of ``a`` in [-1, 1] to [0, 100] % (SPEC section 2).

    Parameters (used by the other kinds; ``absolute`` takes none)
    ----------
    delta_max : float
        Largest step of the policy's output, % per agent step (``> 0``).
    Kp, Ki : float
        The residual's PI gains (% per flow unit, and per flow unit per s).
    """

    kind = "absolute"
    has_memory = False  # command depends on earlier instants (commit after each instant)
    gain, shift = 50.0, 1.0  # p = gain (a + shift), %: the map policy.pt computes inside

    def __init__(self, delta_max: float | None = None, Kp: float | None = None, Ki: float | None = None):
        self.delta_max, self.Kp, self.Ki = delta_max, Kp, Ki

    command_map = None  # absolute: the env's ``env.command_map`` (``bind_command_map``); None: affine

    def bind_command_map(self, command_map) -> None:
        """Make ``pct`` of ``absolute`` the env's command map (a callable ``(B,)`` action -> command %).

        The other kinds keep their own ``pct`` (``envs.commands.check_action_map`` refuses them
        with any map but ``affine``)."""
        if self.kind == "absolute":
            self.command_map = command_map

    def pct(self, a: torch.Tensor) -> torch.Tensor:
        """The policy's output in % (float64), ``p = gain (clip(a, -1, 1) + shift)``, from the actor's
        action ``a``; for ``absolute`` with a bound command map, that map's command."""
        if self.command_map is not None:
            return self.command_map(a)
        return self.gain * (a.to(torch.float64).clamp(-1.0, 1.0) + self.shift)

    def reset(self, u_rest: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """The memory of (the ``mask``ed) envs at rest at command ``u_rest`` (%, ``(B,)``)."""

    def command(self, p: torch.Tensor, e: torch.Tensor, int_e: torch.Tensor) -> torch.Tensor:
        """The command (%) from the policy's output ``p`` (%), at the instant's seen error ``e``
        and error integral ``int_e`` (all ``(B,)`` or ``(B, K)``); changes no memory."""
        return p

    def commit(self, u: torch.Tensor) -> None:
        """The instant's command was applied: update the memory (after the loop ran, so that a
        step the engine refuses changes nothing)."""


def _check_delta_max(kind: str, delta_max) -> float:
    if delta_max is None or not (float(delta_max) > 0 and float(delta_max) < float("inf")):
        raise ConfigError(f"action.delta_max must be > 0 (% of travel per agent step) for action={kind}, "
                          f"got {delta_max!r}")
    return float(delta_max)


@ACTIONS.register("incremental")
class Incremental(ActionMap):
    """``u_t = clip(u_{t-1} + delta_max a, 0, 100)``."""

    kind = "incremental"
    has_memory = True
    shift = 0.0

    def __init__(self, delta_max=None, Kp=None, Ki=None):
        super().__init__(_check_delta_max(self.kind, delta_max))
        self.gain = self.delta_max

    def reset(self, u_rest, mask=None):
        self.u_prev = u_rest.clone() if mask is None else torch.where(mask, u_rest, self.u_prev)

    def command(self, p, e, int_e):
        return (_col(self.u_prev, p) + p).clamp(TRAVEL_MIN, TRAVEL_MAX)

    def commit(self, u):
        self.u_prev = u.reshape(-1)


@ACTIONS.register("residual_pi")
class ResidualPI(ActionMap):
    """``u = clip(u_rest + Kp e + Ki int e + delta_max a, 0, 100)``."""

    kind = "residual_pi"
    shift = 0.0

    def __init__(self, delta_max=None, Kp=None, Ki=None):
        super().__init__(_check_delta_max(self.kind, delta_max), Kp, Ki)
        if Kp is None or Ki is None:
            raise ConfigError("action=residual_pi needs the PI's gains (action.tau_c and the plant's FOPTD model)")
        for name, gain in (("Kp", Kp), ("Ki", Ki)):
            # SIMC's gains are finite and > 0; a file's missing gain reads 0, which would drop the PI silently
            if not (math.isfinite(float(gain)) and float(gain) > 0):
                raise ConfigError(f"action=residual_pi needs the PI's gains finite and > 0 (SIMC's, from action.tau_c "
                                  f"and the plant's FOPTD model), got {name} = {gain!r}")
        self.Kp, self.Ki = float(Kp), float(Ki)
        self.gain = self.delta_max

    def reset(self, u_rest, mask=None):
        self.u_rest = u_rest.clone() if mask is None else torch.where(mask, u_rest, self.u_rest)

    def pi(self, e: torch.Tensor, int_e: torch.Tensor) -> torch.Tensor:
        """The PI's command at the instant, ``u_rest + Kp e + Ki int e`` (%)."""
        return _col(self.u_rest, e) + self.Kp * e + self.Ki * int_e

    def command(self, p, e, int_e):
        return (self.pi(e, int_e) + p).clamp(TRAVEL_MIN, TRAVEL_MAX)


def make_action_map(kind: str, delta_max: float | None = None, Kp: float | None = None,
                    Ki: float | None = None) -> ActionMap:
    """The ``ActionMap`` of ``action.kind`` (a name of ``ACTIONS``)."""
    return ACTIONS.get(kind)(delta_max, Kp, Ki)
