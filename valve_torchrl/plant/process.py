"""The processes the valve feeds (SPEC section 1), as continuous models for ``lti.discretize``.

- ``foptd``: ``G(s) = k e^{-Ls} / (1 + T s)`` with ``k = 3.8163``, ``T = 156.46``, ``L = 2.5`` s.
  The paper prints "L = -2.5"; the delay is 2.5 s.
- ``perturbation`` (Expt-6, **reading**): the FOPTD replaced by
  ``Gp(s) = 1 / ((s+1)(5s+1)(10s+1))``, a plant mismatch at unit gain and no delay.
- ``foptd_perturbed``: the series ``G(s) Gp(s)``, keeping the FOPTD's gain and delay.

The gain is kept outside the model (``discretize(gain=k)``) so that it can differ per batch
element, as the delay can; the time constants are shared by the batch.
"""

from __future__ import annotations

import numpy as np

from valve_torchrl.plant.lti import ContinuousLTI

__all__ = ["PERTURBATION_DEN", "PROCESS_KINDS", "process_model"]

# (s+1)(5s+1)(10s+1), highest power first.
PERTURBATION_DEN = np.polymul(np.polymul([1.0, 1.0], [5.0, 1.0]), [10.0, 1.0])

PROCESS_KINDS = ("foptd", "perturbation", "foptd_perturbed")


def process_model(kind: str, T: float) -> tuple[ContinuousLTI, bool]:
    """Unit-gain, delay-free continuous model of a process kind.

    Parameters
    ----------
    kind : str
        One of ``PROCESS_KINDS``.
    T : float
        FOPTD time constant, s (``> 0``; unused by ``perturbation``).

    Returns
    -------
    model : ContinuousLTI
        The model with gain 1 and ``L = 0``.
    uses_k_and_L : bool
        Whether the process gain ``k`` and delay ``L`` apply to this kind.
    """
    if kind == "foptd":
        return ContinuousLTI.from_tf([1.0], [T, 1.0]), True
    if kind == "perturbation":
        return ContinuousLTI.from_tf([1.0], PERTURBATION_DEN), False
    if kind == "foptd_perturbed":
        return ContinuousLTI.from_tf([1.0], np.polymul([T, 1.0], PERTURBATION_DEN)), True
    raise ValueError(f"plant.kind must be one of {PROCESS_KINDS}, got {kind!r}")
