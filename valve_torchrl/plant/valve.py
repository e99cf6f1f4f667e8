"""The stiction valve: He & Wang's two-parameter model (di Capaci & Scali's form).

Updated once per simulator step ``h``, with ``e_k = u_k - x_{k-1}``:

    x_k = u_k - fD     if e_k >  fS
    x_k = u_k + fD     if e_k < -fS
    x_k = x_{k-1}      if |e_k| <= fS        (the boundary sticks)

``u`` (command) and ``x`` (position) are in % open and lie in [0, 100]: the command is clipped to
the valve's travel before the friction acts, and so is the position. The paper's MATLAB listing
returns 0 when ``|e| == fS``; SPEC calls that a bug, and the paper's reading does not reproduce it.

Two parameters of the same model give the author's released Simulink valve (``reading=author_code``,
README "Two readings of the paper"), whose MATLAB function neither clips nor sticks at the boundary:

- ``clip=False``: neither the command nor the position is clipped to [0, 100] (``valve.clip``);
- ``boundary="zero"``: at exactly ``|e_k| == fS`` the position becomes 0 (``valve.boundary``; its
  ``t_xk = 0`` when no branch holds). ``"stick"`` is the paper's reading.

Because the model is discrete, stick-slip depends on ``h``: keep ``h`` fixed when comparing
controllers.
"""

from __future__ import annotations

import torch

__all__ = ["BOUNDARIES", "TRAVEL_MAX", "TRAVEL_MIN", "slips", "stiction_step"]

TRAVEL_MIN = 0.0  # % open
TRAVEL_MAX = 100.0  # % open
#: ``valve.boundary``: what the valve does at exactly ``|u - x| == fS``.
BOUNDARIES = ("stick", "zero")


def slips(x_prev: torch.Tensor, u: torch.Tensor, f_s: torch.Tensor | float, *, clip: bool = True,
          boundary: str = "stick") -> torch.Tensor:
    """Whether the valve may move this step: ``|clip(u) - x_prev| > fS`` (``>= fS`` at ``boundary="zero"``).

    Never false where :func:`stiction_step` moves the valve (the loop engine commits its chunks at
    the first ``True``); at the ``"zero"`` boundary it is also true for a valve already at 0.

    Shapes broadcast: ``x_prev`` and ``f_s`` are ``(B,)`` or ``(B, 1)``; ``u`` is ``(B,)`` or
    ``(B, K)`` for ``K`` candidate commands against the same stuck position.
    """
    w = u.clamp(TRAVEL_MIN, TRAVEL_MAX) if clip else u
    gap = (w - x_prev).abs()
    return gap >= f_s if boundary == "zero" else gap > f_s


def stiction_step(
    x_prev: torch.Tensor, u: torch.Tensor, f_s: torch.Tensor | float, f_d: torch.Tensor | float, *,
    clip: bool = True, boundary: str = "stick",
) -> torch.Tensor:
    """One valve update.

    Parameters
    ----------
    x_prev : torch.Tensor
        Position at the previous step, %, shape ``(B,)``.
    u : torch.Tensor
        Command this step, %, shape ``(B,)``; clipped to the travel [0, 100] when ``clip``.
    f_s, f_d : float or torch.Tensor
        Static and dynamic friction, % (scalars or shape ``(B,)``), ``0 <= fD <= fS``.
    clip : bool
        Clip the command and the position to the travel [0, 100] % (the paper's reading).
    boundary : str
        ``"stick"``: ``|e| == fS`` sticks (the paper's reading); ``"zero"``: the position becomes 0
        there (the author's Simulink function).

    Returns
    -------
    torch.Tensor
        New position ``x_k``, %, shape ``(B,)``.
    """
    if clip:
        u = u.clamp(TRAVEL_MIN, TRAVEL_MAX)
    e = u - x_prev
    moved = u - f_d * torch.sign(e)
    x = torch.where(e.abs() > f_s, moved, x_prev)
    if boundary == "zero":
        x = torch.where(e.abs() == f_s, torch.zeros_like(x), x)
    return x.clamp(TRAVEL_MIN, TRAVEL_MAX) if clip else x
