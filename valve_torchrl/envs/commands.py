"""How the agent's action becomes the valve command (``env.command_map``), and the action spec it implies.

The two readings of the paper (README "Two readings of the paper") differ here:

- ``affine`` (the paper's text, SPEC section 2): the action is a tanh output ``a`` in [-1, 1] and
  the command is ``u = 50 (a + 1)`` % open. The spec is ``Bounded(-1, 1)``, and an action outside
  it is clipped to it before the map (a linear actor head, ``agent.actor.head=linear``, can leave it).
- ``identity`` (the author's Simulink model): the RL Agent block's output goes straight to the
  valve input, so the action *is* the command in %. With the valve clipped to its travel
  (``valve.clip=true``) the spec is ``Bounded(0, 100)`` and the action is clipped to it (which is
  what the valve would do anyway). With an unclipped valve (``valve.clip=false``, the author's
  function) the spec is ``Unbounded``: the author's ``rlNumericSpec([1 1])`` has no limits, and no
  command is ever clipped. A non-finite command is refused (it has no physical meaning).

``COMMAND_MAPS`` is the one registry of maps; ``ValveEnv`` takes its action spec and its command
from the map, and ``policy.pt`` declares the map it was trained with (``agents.export``).

With ``action=`` (``controllers.actions``) the map is ``action=absolute``'s: the env binds it to
that kind's ``ActionMap.pct``. ``incremental`` and ``residual_pi`` take an action in [-1, 1]
scaled by ``action.delta_max``, which is the ``affine`` map's action space; under ``identity``
the action would be an absolute command, so :func:`check_action_map` refuses the pair.
"""

from __future__ import annotations

import math

import torch
from torchrl.data import Bounded, TensorSpec, Unbounded

from valve_torchrl.plant.valve import TRAVEL_MAX, TRAVEL_MIN
from valve_torchrl.registry import ConfigError, Registry

__all__ = ["COMMAND_MAPS", "CommandMap", "action_to_command", "check_action_map", "command_to_action"]


def action_to_command(a: torch.Tensor) -> torch.Tensor:
    """Normalised action in [-1, 1] to valve command in % (affine)."""
    return 50.0 * (a + 1.0)


def command_to_action(u: torch.Tensor) -> torch.Tensor:
    """Valve command in % to the normalised action (the inverse of :func:`action_to_command`)."""
    return u / 50.0 - 1.0


class CommandMap:
    """One ``env.command_map`` option for a valve that clips (``valve_clip``) or not.

    ``bounds`` is the action interval the spec admits (``None``: unbounded), ``spec`` the TorchRL
    spec, and calling the map turns a ``(B,)`` action into the ``(B,)`` float64 command in %.
    """

    name: str

    def __init__(self, valve_clip: bool = True):
        self.valve_clip = bool(valve_clip)

    def bounds(self) -> tuple[float, float] | None:
        raise NotImplementedError

    def spec(self, shape, device=None, dtype: torch.dtype = torch.float32) -> TensorSpec:
        """The action spec: ``Bounded`` over :meth:`bounds`, or ``Unbounded``."""
        b = self.bounds()
        if b is None:
            return Unbounded(shape=shape, dtype=dtype, device=device)
        return Bounded(b[0], b[1], shape=shape, dtype=dtype, device=device)

    def export_bounds(self) -> tuple[float, float]:
        """The bounds as ``policy.pt`` clamps to them (``-inf, inf`` when unbounded)."""
        b = self.bounds()
        return (-math.inf, math.inf) if b is None else b

    def __call__(self, action: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError


#: ``env.command_map`` -> its ``CommandMap`` class.
COMMAND_MAPS: Registry[type[CommandMap]] = Registry("env.command_map")


@COMMAND_MAPS.register("affine")
class AffineCommand(CommandMap):
    """``u = 50 (clip(a, -1, 1) + 1)``: the paper's normalised action over the valve's travel."""

    name = "affine"

    def bounds(self) -> tuple[float, float]:
        return (-1.0, 1.0)

    def __call__(self, action: torch.Tensor) -> torch.Tensor:
        # A NaN survives the clip, and the engine refuses it before it changes any state.
        return action_to_command(action.clamp(-1.0, 1.0).to(torch.float64))


@COMMAND_MAPS.register("identity")
class IdentityCommand(CommandMap):
    """``u = a``: the action is the command in % (the author's model); clipped to the travel only
    where the valve clips (where clipping changes nothing the valve would not do itself)."""

    name = "identity"

    def bounds(self) -> tuple[float, float] | None:
        return (TRAVEL_MIN, TRAVEL_MAX) if self.valve_clip else None

    def __call__(self, action: torch.Tensor) -> torch.Tensor:
        u = action.to(torch.float64)
        if self.valve_clip:
            return u.clamp(TRAVEL_MIN, TRAVEL_MAX)
        if bool(torch.isinf(u).any()):  # NaN goes on to the engine's own check, as under affine
            bad = torch.isinf(u).nonzero().flatten().tolist()
            raise FloatingPointError(f"action: infinite command in envs {bad} (env.command_map=identity with "
                                     "valve.clip=false passes the action unclipped); the env's state is unchanged")
        return u


def check_action_map(action_kind: str, command_map: str) -> None:
    """Refuse an ``action=`` kind that the ``env.command_map`` cannot carry (``ConfigError`` naming both).

    Only ``action=absolute`` takes the ``identity`` map; ``incremental`` and ``residual_pi`` need
    the ``affine`` map's action in [-1, 1] (module docstring).
    """
    if action_kind != "absolute" and command_map != "affine":
        raise ConfigError(f"action={action_kind} scales an action in [-1, 1] by action.delta_max, which needs "
                          f"env.command_map=affine; env.command_map={command_map} makes the action the command "
                          "itself: use action=absolute with it, or env.command_map=affine")
