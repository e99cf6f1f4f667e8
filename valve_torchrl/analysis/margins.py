"""Margins and closed loops of LTI models with python-control: systems in, JSON-ready dicts out.

The stability analysis (:mod:`valve_torchrl.analysis.stability`) and its figures
(:mod:`valve_torchrl.reporting.stability_figures`) both build the loops here, so a figure shows
exactly the loop whose margins ``stability.json`` reports. Frequencies are in rad/s, times in s,
poles and zeros are ``[re, im]`` pairs sorted by real then imaginary part.
"""

from __future__ import annotations

import math
from typing import Any

import control
import numpy as np

__all__ = [
    "analyse_loop",
    "analyse_open_loop",
    "closed_loop_step",
    "loop_margins",
    "loop_systems",
    "pairs",
    "snap_integrators",
    "with_delay",
]


def snap_integrators(den, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Set the real roots of ``den`` with ``|p| < tol`` (rad/s) to exactly 0.

    Returns
    -------
    den_new : ndarray, shape like `den`
        The polynomial (unchanged, bit for bit, when nothing is snapped).
    snapped : ndarray of complex
        The roots that were replaced.
    """
    den = np.asarray(den, dtype=float)
    roots = np.roots(den)
    real = np.abs(roots.imag) <= 1e-12 * np.maximum(1.0, np.abs(roots))
    mask = real & (np.abs(roots) < tol)
    if not mask.any():
        return den.copy(), np.zeros(0, dtype=complex)
    return den[0] * np.real(np.poly(np.where(mask, 0.0, roots))), roots[mask]


def with_delay(sys: control.TransferFunction, delay: float, pade_order: int) -> control.TransferFunction:
    """``sys`` times a Pade approximant of ``e^{-delay s}`` (``sys`` itself when ``delay <= 0``)."""
    if delay <= 0:
        return sys
    return sys * control.tf(*control.pade(float(delay), int(pade_order)))


def pairs(z) -> list[list[float]]:
    """Complex values as sorted ``[re, im]`` pairs (JSON has no complex numbers)."""
    z = np.atleast_1d(np.asarray(z, dtype=complex))
    z = z[np.lexsort((z.imag, z.real))]
    return [[float(v.real), float(v.imag)] for v in z]


def loop_margins(L: control.TransferFunction) -> dict[str, Any]:
    """Gain and phase margins of the open loop ``L`` (``control.stability_margins``), JSON-ready.

    Returns
    -------
    dict
        ``gm`` (ratio) and ``gm_db``, null with ``gm_infinite`` when ``L`` never crosses -180 deg;
        ``pm_deg``, null with ``pm_infinite`` when ``|L|`` never crosses 1; the crossovers
        ``phase_crossover_rad_s`` (where GM is read) and ``gain_crossover_rad_s`` (PM), null when
        absent; ``stability_margin`` (min distance of the Nyquist curve to -1) at
        ``stability_margin_rad_s``.
    """
    gm, pm, sm, wpc, wgc, wms = (float(v) for v in control.stability_margins(L))

    def fin(v):
        return v if math.isfinite(v) else None

    gm_inf = not math.isfinite(gm)
    return {
        "gm": None if gm_inf else gm,
        "gm_db": None if gm_inf or gm <= 0 else 20.0 * math.log10(gm),
        "gm_infinite": gm_inf,
        "pm_deg": fin(pm),
        "pm_infinite": not math.isfinite(pm),
        "phase_crossover_rad_s": fin(wpc),
        "gain_crossover_rad_s": fin(wgc),
        "stability_margin": fin(sm),
        "stability_margin_rad_s": fin(wms),
    }


#: Time constants of the slowest stable pole that a default horizon must cover, and the horizon
#: used where python-control's does not (in those time constants).
MIN_TIME_CONSTANTS, EXTENDED_TIME_CONSTANTS = 5.0, 10.0


def closed_loop_step(T: control.TransferFunction, duration: float | None = None):
    """Unit-step response of ``T``: ``(t, y)``, each shape (K,).

    ``duration`` None: python-control's horizon, unless it is shorter than
    :data:`MIN_TIME_CONSTANTS` time constants of ``T``'s slowest stable pole; then
    :data:`EXTENDED_TIME_CONSTANTS` of them. python-control sizes its horizon from the poles it
    deems well conditioned, so a loop with a slow mode and the Pade delay's fast poles got a
    horizon of 17 s for a time constant of 7480 s, a response cut long before it settled (and
    ``step_info`` then failed on it).
    """
    resp = control.step_response(T, T=duration)
    if duration is None:
        re = np.asarray(T.poles()).real
        slow = float(np.max(re)) if re.size else 0.0
        if slow < 0 and float(resp.time[-1]) < MIN_TIME_CONSTANTS / -slow:
            resp = control.step_response(T, T=EXTENDED_TIME_CONSTANTS / -slow)
    return np.asarray(resp.time, dtype=float), np.asarray(resp.outputs, dtype=float).reshape(-1)


def analyse_open_loop(L: control.TransferFunction, step_duration: float | None) -> dict[str, Any]:
    """Margins of ``L`` and the poles, stability and step metrics of ``feedback(L, 1)``.

    Returns
    -------
    dict
        :func:`loop_margins` keys plus ``open_loop`` (``poles``, ``zeros``,
        ``n_unstable_poles``) and ``closed_loop`` (``stable``, ``max_real_part``, ``poles``,
        ``dc_gain`` and ``step_info``, both null when unstable).
    """
    out = loop_margins(L)
    ol_poles = np.asarray(L.poles())
    out["open_loop"] = {
        "poles": pairs(ol_poles),
        "zeros": pairs(L.zeros()),
        "n_unstable_poles": int(np.sum(ol_poles.real > 0)),
    }
    T = control.feedback(L, 1)
    cl = np.asarray(T.poles())
    stable = bool(np.all(cl.real < 0))
    info = None
    if stable:
        t, y = closed_loop_step(T, step_duration)
        info = {k: float(v) for k, v in control.step_info(y, T=t, yfinal=float(control.dcgain(T))).items()}
    out["closed_loop"] = {
        "stable": stable,
        "max_real_part": float(np.max(cl.real)),
        "poles": pairs(cl),
        "dc_gain": float(np.real(control.dcgain(T))) if stable else None,
        "step_info": info,
    }
    return out


def analyse_loop(
    C: control.TransferFunction, P: control.TransferFunction, *, c_delay: float = 0.0,
    p_delay: float = 0.0, pade_order: int = 6, step_duration: float | None = None,
) -> dict[str, Any]:
    """Margins and closed loop of ``L = C e^{-c_delay s} P e^{-p_delay s}``.

    Parameters
    ----------
    C, P : control.TransferFunction
        Controller (e -> u) and plant (u -> y), continuous, time in s.
    c_delay, p_delay : float, optional
        Input delays, s, each replaced by a Pade approximant of order `pade_order`.
    step_duration : float, optional
        Horizon of the closed-loop step response behind ``step_info``, s.

    Returns
    -------
    dict
        As :func:`analyse_open_loop`.
    """
    L = with_delay(C, c_delay, pade_order) * with_delay(P, p_delay, pade_order)
    return analyse_open_loop(L, step_duration)


def loop_systems(doc: dict[str, Any]) -> dict[str, control.TransferFunction]:
    """The loops of a ``stability.json`` document, as python-control systems.

    Returns ``C``, ``P`` (analysis models, delays as Pade approximants), ``L = C P`` and
    ``T = feedback(L, 1)``; with an analytic controller also ``C_analytic``, ``L_analytic`` and
    ``T_analytic`` (with the estimated ``P``). The analysis and the figures both build the loops
    here, so a figure shows exactly the loop whose margins the JSON reports.
    """
    n = int(doc["analysis"]["pade_order"])

    def model(m, den_key="den_analysis"):
        return with_delay(control.tf(m["num"], m[den_key]), float(m["iodelay"]), n)

    C, P = model(doc["C"]), model(doc["P"])
    out = {"C": C, "P": P, "L": C * P, "T": control.feedback(C * P, 1)}
    if doc.get("analytic_C"):
        Ca = control.tf(doc["analytic_C"]["num"], doc["analytic_C"]["den"])
        out.update(C_analytic=Ca, L_analytic=Ca * P, T_analytic=control.feedback(Ca * P, 1))
    return out
