"""Linear time-invariant pieces of the loop, discretised exactly, in batched torch.

Every linear block of the loop (the process, the PID's integrator and filter, the RL observation's
error integral) is a continuous state-space model ``dz/dt = A z + B w(t - L)``, ``y = C z`` whose
input ``w`` is held constant over each simulator step ``h`` (zero-order hold). Such a model has an
exact discrete form, even when the delay ``L`` is not a multiple of ``h`` (Astrom & Wittenmark,
*Computer-Controlled Systems*, sec. 2.3). Write ``L = m h + d`` with ``0 <= d < h``; then

    z[n+1] = Phi z[n] + Gamma0 w[n-m] + Gamma1 w[n-m-1]
    Phi    = e^{A h}
    Gamma0 = int_0^{h-d} e^{A s} ds B
    Gamma1 = e^{A (h-d)} int_0^{d} e^{A s} ds B

For the FOPTD ``k e^{-Ls}/(1+Ts)`` this is SPEC's
``y[n+1] = a y[n] + k(1-e^{-(h-d)/T}) x[n-m] + k(e^{-(h-d)/T} - a) x[n-m-1]``.

Because the valve is stuck most of the time, the loop is linear for long stretches. ``lti_scan``
advances a linear recurrence over a whole chunk of steps at once (a log-depth doubling scan), which
is what makes 2 million simulator steps take seconds rather than minutes (see ``loop.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.signal
import torch

__all__ = ["ContinuousLTI", "DiscreteLTI", "discretize", "lti_scan", "split_delay"]

# Delays within this many simulator steps of a whole multiple are treated as whole: 2.5 s / 0.1 s
# is 24.999999999999996 in floating point, and the 1e-16 s remainder is noise, not physics.
_DELAY_SNAP = 1e-9


@dataclass(frozen=True)
class ContinuousLTI:
    """A strictly proper continuous SISO model with an input delay.

    Attributes
    ----------
    A, B, C : np.ndarray
        State-space matrices, shapes ``(n, n)``, ``(n,)`` and ``(n,)``.
    L : float
        Input delay, s (``>= 0``).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    L: float = 0.0

    @staticmethod
    def from_tf(num, den, L: float = 0.0) -> ContinuousLTI:
        """Build from transfer-function coefficients (highest power first).

        The model must be strictly proper: the simulator's output at step ``n`` may not depend on
        the input at step ``n``, which is what lets the loop run the controller before the plant.
        """
        num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
        den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
        if len(num) >= len(den):
            raise ValueError(f"transfer function must be strictly proper (num {num}, den {den})")
        A, B, C, D = scipy.signal.tf2ss(num, den)
        return ContinuousLTI(A=A, B=B[:, 0], C=C[0], L=float(L))

    @property
    def order(self) -> int:
        return self.A.shape[0]

    @property
    def dc_gain(self) -> float:
        """Static gain ``-C A^{-1} B`` (the model must have no pole at the origin)."""
        return float(-self.C @ np.linalg.solve(self.A, self.B))


@dataclass(frozen=True)
class DiscreteLTI:
    """Exact ZOH discretisation of a ``ContinuousLTI``, batched over its input path.

    Attributes
    ----------
    Phi : torch.Tensor
        Transition matrix, shape ``(n, n)`` (shared by the batch).
    Gamma0, Gamma1 : torch.Tensor
        Input vectors for ``w[n-m]`` and ``w[n-m-1]``, shape ``(B, n)`` or ``(n,)``.
    C : torch.Tensor
        Output vector, shape ``(B, n)`` or ``(n,)``.
    m : torch.Tensor
        Whole-step part of the delay, int64, shape ``(B,)`` or ``()``.
    h : float
        Simulator step, s.
    """

    Phi: torch.Tensor
    Gamma0: torch.Tensor
    Gamma1: torch.Tensor
    C: torch.Tensor
    m: torch.Tensor
    h: float

    @property
    def order(self) -> int:
        return self.Phi.shape[-1]

    def steady_state(self, w: torch.Tensor) -> torch.Tensor:
        """State at rest under constant input ``w`` (shape ``(B,)``), shape ``(B, n)``."""
        n = self.order
        eye = torch.eye(n, dtype=self.Phi.dtype, device=self.Phi.device)
        gain = torch.linalg.solve(eye - self.Phi, (self.Gamma0 + self.Gamma1).T)  # (n, B) or (n,)
        return (gain.T * w.unsqueeze(-1)) if gain.dim() == 2 else gain * w.unsqueeze(-1)

    def dc_gain(self) -> torch.Tensor:
        """Static gain from input to output, shape ``(B,)`` or ``()``."""
        one = torch.ones((), dtype=self.Phi.dtype, device=self.Phi.device)
        return (self.steady_state(one.expand(self.Gamma0.shape[:-1])) * self.C).sum(-1)


def split_delay(L: float | torch.Tensor, h: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Split a delay into whole steps and a remainder: ``L = m h + d``, ``0 <= d < h``.

    Returns ``(m, d)`` as int64 and float64 tensors of ``L``'s shape.
    """
    L = torch.as_tensor(L, dtype=torch.float64)
    ratio = L / h
    m = torch.floor(ratio + _DELAY_SNAP)
    d = torch.clamp((ratio - m) * h, min=0.0)
    d = torch.where(d < _DELAY_SNAP * h, torch.zeros_like(d), d)
    return m.to(torch.int64), d


def _integral_terms(A: torch.Tensor, B: torch.Tensor, tau: torch.Tensor):
    """``(e^{A tau}, int_0^tau e^{A s} ds B)`` for a batch of ``tau`` (Van Loan's block exponential).

    Shapes: ``A (n, n)``, ``B (n,)``, ``tau (K,)`` -> ``(K, n, n)``, ``(K, n)``.
    """
    n = A.shape[0]
    M = torch.zeros(tau.shape[0], n + 1, n + 1, dtype=A.dtype, device=A.device)
    M[:, :n, :n] = A
    M[:, :n, n] = B
    E = torch.linalg.matrix_exp(M * tau[:, None, None])
    return E[:, :n, :n], E[:, :n, n]


def discretize(
    sys: ContinuousLTI,
    h: float,
    gain: torch.Tensor | float = 1.0,
    L: torch.Tensor | float | None = None,
    *,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
) -> DiscreteLTI:
    """Exact ZOH discretisation with a (possibly fractional, possibly per-batch) input delay.

    Parameters
    ----------
    sys : ContinuousLTI
        The model; ``sys.L`` is used unless ``L`` is given.
    h : float
        Simulator step, s (``> 0``).
    gain : float or torch.Tensor
        Input gain multiplying ``B``, scalar or shape ``(B,)`` (the process gain ``k`` per env).
    L : float or torch.Tensor, optional
        Input delay, s, scalar or shape ``(B,)``.

    Returns
    -------
    DiscreteLTI
        ``Gamma0``/``Gamma1`` batched like ``gain`` and ``L`` broadcast together.
    """
    if not h > 0:
        raise ValueError(f"sim.dt must be > 0 s, got {h}")
    L = sys.L if L is None else L
    m, d = split_delay(L, h)
    A = torch.as_tensor(sys.A, dtype=torch.float64)
    B = torch.as_tensor(sys.B, dtype=torch.float64)
    Phi, _ = _integral_terms(A, B, torch.tensor([h], dtype=torch.float64))
    flat_d = d.reshape(-1)
    E_hd, int_hd = _integral_terms(A, B, h - flat_d)  # over [0, h-d]
    _, int_d = _integral_terms(A, B, flat_d)  # over [0, d]
    gamma0 = int_hd
    gamma1 = torch.einsum("kij,kj->ki", E_hd, int_d)
    gain = torch.as_tensor(gain, dtype=torch.float64)
    batch_shape = torch.broadcast_shapes(d.shape, gain.shape)
    n = A.shape[0]
    gamma0 = gamma0.reshape(*d.shape, n) * gain.unsqueeze(-1)
    gamma1 = gamma1.reshape(*d.shape, n) * gain.unsqueeze(-1)
    C = torch.as_tensor(sys.C, dtype=torch.float64)
    out = DiscreteLTI(
        Phi=Phi[0],
        Gamma0=gamma0.expand(*batch_shape, n),
        Gamma1=gamma1.expand(*batch_shape, n),
        C=C,
        m=m.expand(batch_shape),
        h=float(h),
    )
    return DiscreteLTI(
        **{
            k: (v.to(dtype=dtype if v.is_floating_point() else v.dtype, device=device).contiguous())
            if isinstance(v, torch.Tensor)
            else v
            for k, v in out.__dict__.items()
        }
    )


def _apply(z: torch.Tensor, m_T: torch.Tensor) -> torch.Tensor:
    """``z @ m_T`` over the last dim; a plain multiply for 1-state models (no bmm call)."""
    return z * m_T[0, 0] if m_T.shape == (1, 1) else z @ m_T


class ScanPowers:
    """Cached powers ``Phi^j`` for ``lti_scan`` (shared by every chunk of one simulation)."""

    def __init__(self, Phi: torch.Tensor, max_len: int):
        self.max_len = max_len
        n = Phi.shape[-1]
        self.Phi_T = Phi.T.contiguous()
        self.is_identity = bool(torch.equal(Phi, torch.eye(n, dtype=Phi.dtype, device=Phi.device)))
        powers = [torch.eye(n, dtype=Phi.dtype, device=Phi.device)]
        # Repeated multiplication, not matrix_power per entry: the chunk needs all of them.
        for _ in range(max_len):
            powers.append(powers[-1] @ Phi)
        self.powers = torch.stack(powers)  # (max_len+1, n, n)
        self.powers_T = self.powers.transpose(-1, -2).contiguous()
        self.scalar_powers = self.powers[:, 0, 0].contiguous() if n == 1 else None
        n_levels = max(1, math.ceil(math.log2(max(max_len, 2))))
        self.doubling = [self.powers_T[1 << lvl] for lvl in range(n_levels) if (1 << lvl) <= max_len]


def lti_scan(powers: ScanPowers, z0: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Run ``z[j+1] = Phi z[j] + v[j]`` over a chunk in ``O(log K)`` torch calls.

    Parameters
    ----------
    powers : ScanPowers
        Powers of ``Phi`` for chunks up to ``powers.max_len`` steps.
    z0 : torch.Tensor
        Initial state, shape ``(B, n)``.
    v : torch.Tensor
        Inputs per step, shape ``(B, K, n)``, ``K <= powers.max_len``.

    Returns
    -------
    torch.Tensor
        States ``z[1..K]``, shape ``(B, K, n)``.
    """
    K = v.shape[1]
    if K == 1:  # the common case when the valve slips every step: skip the scan machinery
        return (_apply(z0, powers.Phi_T) + v[:, 0])[:, None]
    if powers.is_identity:  # an integrator: the scan is a running sum
        return z0[:, None] + v.cumsum(1)
    acc = v.clone()
    # Hillis-Steele doubling: after level l, acc[j] sums the last 2^(l+1) inputs, each pushed
    # through the right power of Phi. The right-hand side is materialised before the in-place add,
    # so overlapping slices read the previous level, as the recurrence requires.
    for lvl, p_T in enumerate(powers.doubling):
        s = 1 << lvl
        if s >= K:
            break
        acc[:, s:] += _apply(acc[:, :-s], p_T)
    if powers.scalar_powers is not None:
        return acc + z0[:, None] * powers.scalar_powers[1 : K + 1, None]
    return acc + torch.einsum("kij,bj->bki", powers.powers[1 : K + 1], z0)


def tf_to_numpy(sys: ContinuousLTI):
    """``(num, den)`` of the delay-free part, highest power first (for python-control)."""
    num, den = scipy.signal.ss2tf(sys.A, sys.B[:, None], sys.C[None, :], np.zeros((1, 1)))
    return np.trim_zeros(num[0], "f"), den
