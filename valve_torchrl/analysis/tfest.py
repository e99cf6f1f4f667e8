"""Continuous-time transfer-function estimation from sampled data (like MATLAB's ``tfest``).

python-control has no system identification. :func:`estimate_tf` fits a SISO
``B(s)/A(s)`` with a known input delay by SRIVC (Garnier, Mensler & Richard 2003,
"Continuous-time model identification from sampled data", Int. J. Control 76(13))
followed by output-error least squares; :func:`simulate_tf` simulates such a model
exactly for a zero-order-held input.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import control
import numpy as np
from scipy.linalg import expm
from scipy.optimize import least_squares
from scipy.signal import lfilter

__all__ = ["TFEstimate", "estimate_tf", "simulate_tf"]

_DT_RTOL = 1e-3  # allowed relative jitter of the sample interval
_SAMPLES_PER_PARAM = 10  # minimum record length per estimated coefficient
_SRIVC_MAX_ITER = 30
_SRIVC_TOL = 1e-9
_N_STARTS = 7  # state-variable-filter bandwidths SRIVC is started from


@dataclass(frozen=True, eq=False)
class TFEstimate:
    """Result of :func:`estimate_tf`; the model is ``y = y0 + sys e^{-iodelay s} (u - u0)``.

    Attributes
    ----------
    sys : control.TransferFunction
        ``B(s)/A(s)`` with monic ``A``, time in seconds, *without* the delay.
    num, den : ndarray, shape (n_zeros + 1,), (n_poles + 1,)
        Coefficients of ``B`` and monic ``A``, highest power of ``s`` first.
    iodelay, dt : float
        Input delay (given, not estimated) and sample interval, in seconds.
    u0, y0 : float
        Operating point, in the units of `u` and `y`.
    y_sim : ndarray, shape (N,)
        Model output on the data, in the units of `y`.
    fit_percent, mse : float
        NRMSE fit ``100 (1 - ||y - y_sim|| / ||y - mean(y)||)`` (as MATLAB reports
        it) and ``mean((y - y_sim)**2)`` (units of `y` squared).
    n_iter : int
        Iterations of the last stage: SRIVC iterations or output-error residual
        evaluations.
    converged : bool
        Whether the last stage met its tolerance within its iteration limit.
    method : str
        ``"srivc"`` or ``"srivc+oe"``.
    """

    sys: control.TransferFunction
    num: np.ndarray
    den: np.ndarray
    iodelay: float
    dt: float
    u0: float
    y0: float
    y_sim: np.ndarray
    fit_percent: float
    mse: float
    n_iter: int
    converged: bool
    method: str


# --- exact discretisation of p^i/A(p) (controllable canonical form) ------------


def _out(num, den):
    """(C, D) of num/den in the realisation ``A = [-den[1:]; I 0]``, ``B = e1``."""
    nump = np.concatenate([np.zeros(len(den) - len(num)), num])
    return (nump[1:] - nump[0] * den[1:])[None, :], nump[0]


def _expm_blocks(den, h, extra):
    """expm of ``[[A, B, 0], [0, 0, 1], [0, 0, 0]] * h`` (``extra`` = 0 or 1 trailing blocks)."""
    n = len(den) - 1
    m = np.zeros((n + 1 + extra, n + 1 + extra))
    m[0, :n] = -den[1:] * h
    m[1:n, : n - 1] = np.eye(n - 1) * h
    m[0, n] = h
    if extra:
        m[n, n + 1] = 1.0
    return expm(m)[:n]


def _zoh(den, h, frac):
    """Held input delayed by ``frac*h``: ``x+ = Phi x + B0 v[k] + B1 v[k-1]`` (B1=None: frac=0)."""
    n = len(den) - 1
    e1 = _expm_blocks(den, (1.0 - frac) * h, 0)
    if frac == 0.0:
        return e1[:, :n], e1[:, n:], None
    e2 = _expm_blocks(den, frac * h, 0)
    return e1[:, :n] @ e2[:, :n], e1[:, n:], e1[:, :n] @ e2[:, n:]


def _foh(den, h):
    """Linearly interpolated input: ``xi+ = Phi xi + G v``, ``y = C xi + (D + C L) v``."""
    n = len(den) - 1
    e = _expm_blocks(den, h, 1)
    phi, g0, lam = e[:, :n], e[:, n : n + 1], e[:, n + 1 :]
    return phi, phi @ lam + g0 - lam, lam


def _coeffs(phi, b0, b1, c, d):
    """lfilter (b, a) of ``c (zI-phi)^-1 (b0 + b1/z) + d z^-[b1 given]``.

    ``c adj(zI-phi) b = det(zI-phi+bc) - det(zI-phi)`` avoids a per-sample state loop.
    """
    a = np.poly(phi)
    n0 = np.poly(phi - b0 @ c) - a
    if b1 is None:
        return n0 + d * a, a
    n1 = np.poly(phi - b1 @ c) - a + d * a  # with a fractional delay, y[k] sees v[k-1]
    return np.append(n0, 0.0) + np.insert(n1, 0, 0.0), a


def _sim(num, den, h, v, frac):
    """Response of num/den (monic den) to held `v` delayed by ``frac*h``, zero initial state."""
    phi, b0, b1 = _zoh(den, h, frac)
    return lfilter(*_coeffs(phi, b0, b1, *_out(num, den)), v)


def _scale(poly, w, n):
    """Coefficients of ``poly(s) / w**n`` in the variable ``s / w``, highest power first."""
    return poly * w ** (np.arange(len(poly))[::-1] - n)


def _freq_scale(den, lo, hi):
    """Geometric-mean magnitude of the nonzero roots of monic `den`, clipped to [lo, hi].

    Time measured in its inverse makes the coefficients O(1); the clip keeps a
    near-integrator (root ~1e-19) from blowing the numerator scale up.
    """
    nz = np.flatnonzero(den[1:])
    if nz.size == 0:
        return float(np.sqrt(lo * hi))
    j = nz[-1] + 1  # den[j] is the product of j nonzero roots
    return float(np.clip(abs(den[j]) ** (1.0 / j), lo, hi))


def _reflect(den):
    """Mirror right-half-plane roots of monic `den` into the left half-plane."""
    r = np.roots(den)
    return den if np.all(r.real <= 0) else np.real(np.poly(np.where(r.real > 0, -r.conj(), r)))


def _prepare(t, u, iodelay):
    """Validate `t`, `u`, `iodelay`; return (u, dt, whole-sample delay, fractional delay)."""
    u = _finite(u, "u")
    t = _finite(t, "t")
    if t.size != u.size:
        raise ValueError(f"t and u must have the same length; got {t.size}, {u.size}")
    if t.size < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    dt = (t[-1] - t[0]) / (t.size - 1)
    if np.max(np.abs(np.diff(t) - dt)) > _DT_RTOL * dt:
        raise ValueError(f"t must be uniformly sampled (relative jitter <= {_DT_RTOL:g})")
    iodelay = float(iodelay)
    if not np.isfinite(iodelay) or iodelay < 0 or iodelay >= 0.5 * t.size * dt:
        raise ValueError(f"iodelay must be >= 0 s and shorter than half the record; got {iodelay}")
    q = iodelay / dt
    d = int(np.floor(q + 1e-9))  # within 1e-9 samples of a whole number: treat as whole
    frac = q - d if q - d > 1e-9 else 0.0
    return u, float(dt), d, float(frac)


def _finite(x, name):
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"{name} must be 1-D; got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} contains NaN or inf")
    return x


def _shift(v, d):
    return np.concatenate([np.zeros(d), v[: v.size - d]])


# --- public API ------------------------------------------------------------------


def simulate_tf(num, den, t, u, iodelay=0.0, *, u0=0.0, y0=0.0):
    """Simulate ``y = y0 + num/den e^{-iodelay s} (u - u0)`` for a zero-order-held input.

    Exact at the sample instants for any delay; the system is at rest, with
    ``u = u0``, before ``t[0]``.

    Parameters
    ----------
    num, den : array_like
        Coefficients of ``G(s)`` (time in seconds), highest power first,
        ``1 <= len(num) <= len(den)``, ``len(den) >= 2``.
    t, u : array_like, shape (N,)
        Uniformly spaced sample times in seconds; input samples, each held until
        the next sample.
    iodelay : float, optional
        Input delay in seconds, >= 0.
    u0, y0 : float, optional
        Operating point: subtracted from `u`, added to the output.

    Returns
    -------
    y : ndarray, shape (N,)
        Output at the times `t`.
    """
    u, dt, d, frac = _prepare(t, u, iodelay)
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    if den.size < 2 or den[0] == 0 or not 1 <= num.size <= den.size:
        raise ValueError("need len(den) >= 2, den[0] != 0 and 1 <= len(num) <= len(den)")
    num, den, n = num / den[0], den / den[0], den.size - 1
    w = _freq_scale(_scale(den, 1.0 / dt, n), 1.0 / u.size, np.pi)  # rad per sample
    return y0 + _sim(_scale(num, w / dt, n), _scale(den, w / dt, n), w, _shift(u - u0, d), frac)


def _srivc(yn, vn, n, m, frac, lam):
    """SRIVC in sample-time units, started from the filter ``1/(p+lam)^n``.

    Returns ``(num, den, n_iter, converged)``; `num` is None if the first step failed.
    """
    den, num = np.poly(-lam * np.ones(n)), None
    for it in range(1, _SRIVC_MAX_ITER + 1):
        # p^i/A(p), i = 0..n, share (Phi, B): only the output row changes.
        zoh, (phi_f, g_f, lam_f) = _zoh(den, 1.0, frac), _foh(den, 1.0)
        xhat = None if num is None else _sim(num, den, 1.0, vn, frac)  # noise-free instrument
        uf, yf, xf = [], [], []
        for i in range(n + 1):
            c, dd = _out(np.eye(1, i + 1).ravel(), den)
            uf.append(lfilter(*_coeffs(*zoh, c, dd), vn))  # exact: v is held
            b_f, a_f = _coeffs(phi_f, g_f, None, c, dd + (c @ lam_f).item())
            yf.append(lfilter(b_f, a_f, yn))  # y is not held: interpolate linearly
            if xhat is not None:
                xf.append(lfilter(b_f, a_f, xhat))
        phi = np.column_stack([-yf[i] for i in range(n - 1, -1, -1)] + uf[m::-1])
        zeta = phi if xhat is None else np.column_stack(
            [-xf[i] for i in range(n - 1, -1, -1)] + uf[m::-1]
        )
        scale = np.linalg.norm(phi, axis=0)  # derivative columns differ by lam**i
        scale[scale == 0] = 1.0
        try:
            theta = np.linalg.solve((zeta / scale).T @ (phi / scale), (zeta / scale).T @ yf[n])
        except np.linalg.LinAlgError:
            return num, den, it, False
        theta /= scale
        new_den, new_num = _reflect(np.concatenate([[1.0], theta[:n]])), theta[n:]
        if num is not None:
            w = _freq_scale(new_den, 1.0 / vn.size, np.pi)
            old = np.concatenate([_scale(den, w, n), _scale(num, w, n)])
            new = np.concatenate([_scale(new_den, w, n), _scale(new_num, w, n)])
            if np.linalg.norm(new - old) <= _SRIVC_TOL * np.linalg.norm(new):
                return new_num, new_den, it, True
        num, den = new_num, new_den
    return num, den, _SRIVC_MAX_ITER, False


def estimate_tf(
    t, u, y, n_poles=3, n_zeros=2, iodelay=0.0, *, method="oe", detrend="initial",
    max_iter=400, tol=1e-10,
):
    """Estimate ``y = y0 + B(s)/A(s) e^{-iodelay s} (u - u0)`` from sampled data.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times in seconds, strictly increasing, uniform to a relative 1e-3.
    u, y : array_like, shape (N,)
        Input (zero-order-held between samples, not constant) and output samples.
        ``N`` must be at least ``10 * (n_poles + n_zeros + 1)``.
    n_poles : int, optional
        Degree of the monic ``A``, >= 1.
    n_zeros : int, optional
        Degree of ``B``, ``0 <= n_zeros <= n_poles``.
    iodelay : float, optional
        Known input delay in seconds, ``0 <= iodelay < N dt / 2``. Exact: whole
        samples shift the input, the remainder enters the ZOH discretisation.
    method : {"oe", "srivc"}, optional
        ``"oe"`` refines the SRIVC estimate by output-error least squares
        (:func:`scipy.optimize.least_squares`); ``"srivc"`` stops after SRIVC.
    detrend : {"initial", "none"}, optional
        ``"initial"``: the record starts at a steady state; ``u0 = u[0]`` and
        ``y0`` starts as the mean of the samples the first input change cannot
        have reached, then (``"oe"``) is estimated with the model, so one noisy
        ``y[0]`` does not bias the fit. ``"none"``: ``u0 = y0 = 0``, at rest.
    max_iter : int, optional
        Maximum residual evaluations of the output-error solver.
    tol : float, optional
        ``ftol = xtol = gtol`` of the output-error solver.

    Returns
    -------
    TFEstimate

    Raises
    ------
    ValueError
        Unequal lengths; NaN/inf; `t` not increasing or not uniform; constant `u`
        or `y`; bad orders, delay, `method` or `detrend`; too few samples.

    Warns
    -----
    UserWarning
        If the estimate has a pole with ``Re > 1e-6 / (N dt)``. SRIVC keeps its
        iterates stable by reflecting poles; the output-error stage is free, so
        an unstable result is what the data ask for.

    Notes
    -----
    SRIVC runs in sample-time units from 7 filter bandwidths in [5/N, 1] rad/sample;
    the start with the lowest output error is refined with time in units of ``1/w``
    (``w`` its geometric-mean pole magnitude) and `u`, `y` scaled to unit
    deviation, so the parameters are O(1) even where coefficients in seconds are 1e-7.
    """
    u, y = _finite(u, "u"), _finite(y, "y")
    if not np.size(t) == u.size == y.size:
        raise ValueError(f"t, u and y must have the same length; got {np.size(t)}, {u.size}, "
                         f"{y.size}")
    u, dt, d, frac = _prepare(t, u, iodelay)
    for name, val, low in (("n_poles", n_poles, 1), ("n_zeros", n_zeros, 0)):
        if not isinstance(val, int | np.integer) or isinstance(val, bool) or val < low:
            raise ValueError(f"{name} must be an integer >= {low}; got {val!r}")
    if n_zeros > n_poles:
        raise ValueError(f"n_zeros ({n_zeros}) must not exceed n_poles ({n_poles})")
    n, m = int(n_poles), int(n_zeros)
    if u.size < _SAMPLES_PER_PARAM * (n + m + 1):
        raise ValueError(
            f"too few samples in t/u/y: {u.size} < {_SAMPLES_PER_PARAM} * {n + m + 1} parameters"
        )
    for name, val, allowed in (("method", method, ("oe", "srivc")),
                               ("detrend", detrend, ("initial", "none"))):
        if val not in allowed:
            raise ValueError(f"{name} must be one of {allowed}; got {val!r}")
    for name, x, why in (("u", u, "no excitation"), ("y", y, "nothing to fit")):
        if np.ptp(x) <= 1e-12 * max(1.0, np.max(np.abs(x))):
            raise ValueError(f"{name} is constant: {why}")

    u0 = y0 = 0.0
    if detrend == "initial":
        u0 = float(u[0])
        # y[:lead] precede any effect of the first input change (delay included).
        lead = int(np.argmax(u != u[0])) + d + (1 if (m < n or frac > 0) else 0)
        y0 = float(np.mean(y[: max(lead, 1)]))
    su, sy = float(np.std(u - u0)), float(np.std(y - y0)) or 1.0
    vn, yn = _shift((u - u0) / su, d), (y - y0) / sy

    best = None
    for lam in np.geomspace(5.0 / u.size, 1.0, _N_STARTS):
        num, den, n_iter, converged = _srivc(yn, vn, n, m, frac, lam)
        if num is not None:
            cost = float(np.sum((yn - _sim(num, den, 1.0, vn, frac)) ** 2))
            if np.isfinite(cost) and (best is None or cost < best[0]):
                best = (cost, num, den, n_iter, converged)
    if best is None:
        raise ValueError("SRIVC failed from every start: u does not excite the system")
    _, num, den, n_iter, converged = best

    offset = 0.0
    if method == "oe":
        w = _freq_scale(den, 1.0 / u.size, np.pi)  # rad/sample
        fit_offset = detrend == "initial"

        def resid(x):
            r = yn - _sim(x[n : n + m + 1], np.concatenate([[1.0], x[:n]]), w, vn, frac)
            return r - x[-1] if fit_offset else r

        x0 = np.concatenate([_scale(den, w, n)[1:], _scale(num, w, n), [0.0] * fit_offset])
        sol = least_squares(
            resid, x0, method="trf", x_scale="jac", ftol=tol, xtol=tol, gtol=tol, max_nfev=max_iter
        )
        den = _scale(np.concatenate([[1.0], sol.x[:n]]), 1.0 / w, n)
        num = _scale(sol.x[n : n + m + 1], 1.0 / w, n)
        offset = float(sol.x[-1]) if fit_offset else 0.0
        n_iter, converged = int(sol.nfev), bool(sol.status > 0)

    den_s, num_s = _scale(den, dt, n), _scale(num, dt, n) * (sy / su)  # to seconds, data units
    y0 += sy * offset
    y_sim = simulate_tf(num_s, den_s, t, u, iodelay, u0=u0, y0=y0)
    err = y - y_sim
    # A pole this close to zero moves the response by < 1e-6 over the record: an integrator.
    if np.any(np.roots(den_s).real > 1e-6 / (u.size * dt)):
        warnings.warn("estimated model is unstable (pole with Re > 0)", stacklevel=2)
    return TFEstimate(
        sys=control.tf(num_s, den_s), num=num_s, den=den_s, iodelay=float(iodelay), dt=dt,
        u0=u0, y0=y0, y_sim=y_sim,
        fit_percent=float(100.0 * (1.0 - np.linalg.norm(err) / np.linalg.norm(y - np.mean(y)))),
        mse=float(np.mean(err**2)), n_iter=n_iter, converged=converged,
        method="srivc+oe" if method == "oe" else "srivc",
    )
