"""What an RL policy observes at its sample instants (``obs=``): one builder for the env and the loop.

Every kind starts with the paper's ``(y, e, int e)`` (SPEC section 2): the flow the controller
sees, the error against the reference it sees, and the error integral run every simulator step
(``controllers.base.ERROR_INTEGRATOR``), sampled at the instant. The kinds add:

=================  ============================================  =======================
``obs.kind``       observation                                   keys after (y, e, int_e)
=================  ============================================  =======================
``paper``          ``(y, e, int e)``                             (none)
``prev_command``   ``+ u_{t-1}``, the command held until now     ``u_prev``
``valve_position`` ``+ x_t``, the stem position a positioner     ``x``
                   reports (the position over the last period)
``history``        ``+ (y_{t-j}, u_{t-j})`` for ``j = 1 .. k``:  ``y_1, u_1, ..., y_k, u_k``
                   each past instant's flow and the command
                   chosen there, newest first (``obs.k``)
=================  ============================================  =======================

The training env (``envs.ValveEnv``) and the evaluation's ``controllers.policy.PolicyController``
both build their observation with an :class:`Observer` of the kind, so the two cannot drift
apart: per instant, ``observe`` builds the vector and ``record`` stores the instant's flow and
chosen command in the kind's memory (``prev_command``, ``history``).

**At a reset** the memory is filled as if the loop had rested forever: the previous command is
the loop's command at rest (``LoopEngine.u`` after its reset; under SPEC's reset, ``x0 = y0/k``),
and every past flow of the history is the flow seen at the first instant.

**Normalisation** (``envs.transforms.make_env``'s fixed ``ObservationNorm``) extends with the
observation, from the physics: ``env.obs_loc``/``env.obs_scale`` give the three base entries
(flow 60/25, error 0/25, integral 0/1000); a past flow takes the flow's; a command or a valve
position, which lie in the travel [0, 100] %, takes loc 50 and scale 50 (so [-1, 1]).
"""

from __future__ import annotations

import torch

from valve_torchrl.registry import ConfigError, Registry

__all__ = ["BASE_KEYS", "OBSERVATIONS", "TRAVEL_NORM", "Observer", "make_observer"]

BASE_KEYS = ("y", "e", "int_e")  # the paper's (y, e, int e), first in every kind
TRAVEL_NORM = (50.0, 50.0)  # (loc, scale) of a command or a valve position, % of travel: [0, 100] -> [-1, 1]

#: ``obs.kind`` -> its ``Observer`` class.
OBSERVATIONS: Registry[type[Observer]] = Registry("obs.kind")


def _col(v: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """A per-env ``(B,)`` value broadcast to ``like`` (``(B,)`` or ``(B, K)``)."""
    return v.view(v.shape[0], *([1] * (like.dim() - 1))).expand_as(like)


@OBSERVATIONS.register("paper")
class Observer:
    """``(y, e, int e)``, the paper's observation, and the face every kind shares.

    Shapes: the signals are ``(B,)`` (the env) or ``(B, K)`` (the loop's controller face; ``K = 1``
    for kinds with memory, which the engine calls once per instant), and ``observe`` returns
    ``(*signals.shape, width)`` in their dtype.
    """

    kind = "paper"
    has_memory = False  # observe depends on earlier instants (record must follow each observe)
    measures_valve = False  # observe reads the valve position x

    def __init__(self, k: int | None = None):
        if k is not None:
            raise ConfigError(f"obs.k applies to obs=history only (obs={self.kind} has no history); "
                              f"leave it null, got {k!r}")

    @property
    def k(self) -> int:
        """Pairs of history (0 for every kind but ``history``)."""
        return 0

    @property
    def keys(self) -> tuple[str, ...]:
        """The observation's entries, in order (what ``policy.pt`` declares as ``obs_keys``)."""
        return BASE_KEYS + self._extra_keys()

    @property
    def width(self) -> int:
        return len(self.keys)

    def _extra_keys(self) -> tuple[str, ...]:
        return ()

    def norm(self, loc, scale) -> tuple[list[float], list[float]]:
        """The full ``(loc, scale)`` of the observation from the base ``(y, e, int e)`` ones."""
        loc, scale = [float(v) for v in loc], [float(v) for v in scale]
        if len(loc) != 3 or len(scale) != 3:
            raise ConfigError(f"env.obs_loc and env.obs_scale must hold 3 values (y, e, int e), got {loc}, {scale}")
        extra = self._extra_norm((loc[0], scale[0]))
        return loc + [m for m, _ in extra], scale + [s for _, s in extra]

    def _extra_norm(self, flow: tuple[float, float]) -> list[tuple[float, float]]:
        return []

    def reset(self, y: torch.Tensor, u_rest: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Fill the memory of (the ``mask``ed) envs at rest: seen flow ``y``, command ``u_rest``, ``(B,)``."""

    def observe(self, y: torch.Tensor, e: torch.Tensor, int_e: torch.Tensor,
                x: torch.Tensor | None = None) -> torch.Tensor:
        """The observation at an instant: seen flow, error, error integral (and valve position)."""
        return torch.stack([y, e, int_e], -1)

    def record(self, y: torch.Tensor, u: torch.Tensor) -> None:
        """Store the instant's seen flow and the command chosen from it (``(B,)`` or ``(B, 1)``)."""


@OBSERVATIONS.register("prev_command")
class PrevCommand(Observer):
    """``(y, e, int e, u_{t-1})``."""

    kind = "prev_command"
    has_memory = True

    def _extra_keys(self):
        return ("u_prev",)

    def _extra_norm(self, flow):
        return [TRAVEL_NORM]

    def reset(self, y, u_rest, mask=None):
        self.u_prev = u_rest.clone() if mask is None else torch.where(mask, u_rest, self.u_prev)

    def observe(self, y, e, int_e, x=None):
        return torch.stack([y, e, int_e, _col(self.u_prev, y)], -1)

    def record(self, y, u):
        self.u_prev = u.reshape(-1)


@OBSERVATIONS.register("valve_position")
class ValvePosition(Observer):
    """``(y, e, int e, x)``: ``x`` is the position the valve held over the last period."""

    kind = "valve_position"
    measures_valve = True

    def _extra_keys(self):
        return ("x",)

    def _extra_norm(self, flow):
        return [TRAVEL_NORM]

    def observe(self, y, e, int_e, x=None):
        if x is None:
            raise ValueError("obs=valve_position observes the valve position: pass x")
        return torch.stack([y, e, int_e, x], -1)


@OBSERVATIONS.register("history")
class History(Observer):
    """``(y, e, int e, y_{t-1}, u_{t-1}, ..., y_{t-k}, u_{t-k})``, ``k >= 1`` (``obs.k``)."""

    kind = "history"
    has_memory = True

    def __init__(self, k: int | None = None):
        if k is None or isinstance(k, bool) or int(k) != k or k < 1:
            raise ConfigError(f"obs.k must be a whole number >= 1 (the pairs (y, u) of history), got {k!r}")
        self._k = int(k)

    @property
    def k(self) -> int:
        return self._k

    def _extra_keys(self):
        return tuple(f"{name}_{j}" for j in range(1, self._k + 1) for name in ("y", "u"))

    def _extra_norm(self, flow):
        return [flow, TRAVEL_NORM] * self._k

    def reset(self, y, u_rest, mask=None):
        fill = torch.stack([y, u_rest.to(y.dtype)], -1).repeat(1, self._k)  # (B, 2k)
        self.past = fill if mask is None else torch.where(mask[:, None], fill, self.past)

    def observe(self, y, e, int_e, x=None):
        if y.dim() == 1:  # the env's (B,): one concatenation (issue 15's env.step budget; the same values)
            return torch.cat([y[:, None], e[:, None], int_e[:, None], self.past], 1)
        B, m = self.past.shape
        past = self.past.view(B, *([1] * (y.dim() - 1)), m).expand(*y.shape, m)
        return torch.cat([torch.stack([y, e, int_e], -1), past], -1)

    def record(self, y, u):
        # newest pair first, the oldest pair dropped: one concatenation of (B, 1), (B, 1), (B, 2k - 2)
        self.past = torch.cat([y.reshape(-1, 1), u.reshape(-1, 1).to(y.dtype), self.past[:, :-2]], 1)


def make_observer(kind: str, k: int | None = None) -> Observer:
    """The ``Observer`` of ``obs.kind`` (a name of ``OBSERVATIONS``), ``obs.k`` for ``history``."""
    return OBSERVATIONS.get(kind)(k)
