"""The stiction valve: He & Wang's two-parameter model (di Capaci & Scali's form).

Updated once per simulator step ``h``, with ``e_k = u_k - x_{k-1}``:

    x_k = u_k - fD     if e_k >  fS
    x_k = u_k + fD     if e_k < -fS
    x_k = x_{k-1}      if |e_k| <= fS        (the boundary sticks)

``u`` (command) and ``x`` (position) are in % open and lie in [0, 100]: the command is clipped to
the valve's travel before the friction acts, and so is the position. The paper's MATLAB listing
returns 0 when ``|e| == fS``; that is a bug and is not reproduced here.

Because the model is discrete, stick-slip depends on ``h``: keep ``h`` fixed when comparing
controllers.
"""

from __future__ import annotations

import torch

__all__ = ["TRAVEL_MAX", "TRAVEL_MIN", "slips", "stiction_step"]

TRAVEL_MIN = 0.0  # % open
TRAVEL_MAX = 100.0  # % open


def slips(x_prev: torch.Tensor, u: torch.Tensor, f_s: torch.Tensor | float) -> torch.Tensor:
    """Whether the valve moves this step: ``|clip(u) - x_prev| > fS``.

    Shapes broadcast: ``x_prev`` and ``f_s`` are ``(B,)`` or ``(B, 1)``; ``u`` is ``(B,)`` or
    ``(B, K)`` for ``K`` candidate commands against the same stuck position.
    """
    return (u.clamp(TRAVEL_MIN, TRAVEL_MAX) - x_prev).abs() > f_s


def stiction_step(
    x_prev: torch.Tensor, u: torch.Tensor, f_s: torch.Tensor | float, f_d: torch.Tensor | float
) -> torch.Tensor:
    """One valve update.

    Parameters
    ----------
    x_prev : torch.Tensor
        Position at the previous step, %, shape ``(B,)``.
    u : torch.Tensor
        Command this step, %, shape ``(B,)``; clipped to the travel [0, 100].
    f_s, f_d : float or torch.Tensor
        Static and dynamic friction, % (scalars or shape ``(B,)``), ``0 <= fD <= fS``.

    Returns
    -------
    torch.Tensor
        New position ``x_k``, %, shape ``(B,)``.
    """
    u = u.clamp(TRAVEL_MIN, TRAVEL_MAX)
    e = u - x_prev
    moved = u - f_d * torch.sign(e)
    return torch.where(e.abs() > f_s, moved, x_prev).clamp(TRAVEL_MIN, TRAVEL_MAX)
