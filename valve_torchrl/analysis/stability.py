"""Stability analysis of a valve loop from a closed-loop record (paper, "Stability Analysis of RL Control").

The paper cannot write the RL controller's transfer function down, so it estimates it: it runs the
closed loop, taps the controller's input and output ``(e, u)`` and the plant's ``(u, y)``, fits
continuous-time models ``C(s)`` (e -> u) and ``P(s)`` (u -> y, the valve with stiction and the
process together, ``P = V G``) with MATLAB's ``tfest(data, np=3, nz=2)``, and reads the gain and
phase margins of the open loop ``L = C P`` off a Bode plot (GM 10.9 dB, PM 68.0 deg; plant fit
97.15 %, MSE 0.7921). This module does the analysis part with
:func:`valve_torchrl.analysis.tfest.estimate_tf` and python-control (SPEC section 4), as pure
functions of the sampled record:

- :func:`estimate_loop` fits ``C`` and ``P``;
- :func:`analyse_record` turns a record into the ``stability.json`` document: both fits, the
  margins and crossovers of ``L`` (:mod:`valve_torchrl.analysis.margins`), the poles and step
  response of ``feedback(L, 1)``, the analytic PID loop, and the paper's values
  (:data:`valve_torchrl.paper.STABILITY`).

The stability app's run (:mod:`valve_torchrl.stability_run`) records the loop, calls
:func:`analyse_record` and writes the files; the figures are
:mod:`valve_torchrl.reporting.stability_figures`.

Readings of the paper (ours, **reading**):

- ``e = r_seen - y``: the error the controller sees (the reference with its noise, minus the
  measured flow). ``u`` is the controller's command, which is also the plant's input: a
  ``plant_input`` disturbance, if configured, is part of the plant's unmodelled input.
- Signals are point samples at the sample instants. For the DDPG agent (``agent_dt = 1 s``) the
  command is exactly held between them, as ``estimate_tf`` assumes; the PID runs every ``sim.dt``,
  so for it the zero-order hold is an approximation.
- An estimated real pole slower than the record can resolve (``|p| < analysis.integrator_tol /
  record length``) is an integrator whose sign is noise: a pole at ``+1e-5`` rad/s (time constant
  50 records) moves the fit by nothing, but it makes ``L(0)`` negative, and python-control then
  reports a phase crossover at ``w = 0`` with a meaningless gain margin. Such poles are set to 0
  for the analysis (``den_analysis``); the raw estimate (``den``) gives the fit, and the margins
  of the raw loop are kept under ``unsnapped``. ``analysis.integrator_tol=0`` turns this off.
- An ``iodelay`` enters the loop as a Pade approximant of order ``analysis.pade_order``.
- A loop with no phase (gain) crossover has an infinite gain (phase) margin: JSON has no inf, so
  it is written as ``null`` with ``gm_infinite`` (``pm_infinite``) true.

Layout of ``stability.json`` (all frequencies in rad/s, times in s, polynomials highest power first,
poles and zeros as ``[re, im]`` pairs):

- ``controller``, ``excitation``, ``record``: what ran (the run's header);
- ``estimation``, ``analysis``, ``process``: the fit's and the analysis' settings, and the linear
  process ``G`` of the plant config;
- ``C``, ``P``: each model's ``num``, ``den`` (raw, monic), ``den_analysis``, ``snapped_poles``,
  ``poles``, ``zeros``, ``iodelay``, ``u0``, ``y0``, ``fit_percent``, ``mse``, ``converged``,
  ``warnings``, ...;
- ``gm`` (ratio), ``gm_db``, ``gm_infinite``, ``pm_deg``, ``pm_infinite``, ``phase_crossover_rad_s``
  (where GM is read), ``gain_crossover_rad_s`` (where PM is read), ``stability_margin``,
  ``stability_margin_rad_s``, ``open_loop`` (poles, zeros, unstable-pole count), ``closed_loop``
  (``stable``, ``poles``, ``max_real_part``, ``step_info``) -- all of the estimated ``C P``;
- ``unsnapped``: the same margins for the raw (unsnapped) models;
- ``analytic_C``: for the PID, its analytic ``C(s)`` with the same analysis of ``C_analytic P_est``
  and, as a reference, of ``C_analytic G`` with the linear process ``G`` (valve ignored);
- ``paper``: the paper's reported values, its printed ``C`` and ``P``, and the margins that
  python-control computes from those printed models (10.85 dB, 68.05 deg).
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import control
import numpy as np

from valve_torchrl.analysis.margins import (
    analyse_loop,
    analyse_open_loop,
    loop_margins,
    loop_systems,
    pairs,
    snap_integrators,
)
from valve_torchrl.analysis.tfest import TFEstimate, estimate_tf
from valve_torchrl.config import AnalysisConfig, EstimationConfig, ModelOrderConfig, PlantConfig
from valve_torchrl.paper import STABILITY as PAPER

log = logging.getLogger(__name__)

__all__ = ["PAPER", "LoopEstimate", "analyse_record", "estimate_loop", "model_doc", "process_tf"]


@dataclass(frozen=True)
class LoopEstimate:
    """The two fits of :func:`estimate_loop` and the warnings each raised (messages)."""

    C: TFEstimate  # e -> u
    P: TFEstimate  # u -> y
    warnings: dict[str, list[str]]


def _fit(label: str, t, inp, out, order: ModelOrderConfig, est: EstimationConfig):
    # The estimator warns when its result has a right-half-plane pole; here that is a finding to
    # report (in stability.json), not a failure, so it is recorded and logged instead of raised.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            fit = estimate_tf(t, inp, out, int(order.n_poles), int(order.n_zeros), float(order.iodelay),
                              method=est.method, detrend=est.detrend, initial_state=est.initial_state)
        except ValueError as err:
            raise ValueError(f"{label}: {err}") from None
    msgs = [str(w.message) for w in caught]
    for m in msgs:
        log.warning("%s: %s", label, m)
    return fit, msgs


def estimate_loop(t, e, u, y, estimation: EstimationConfig | None = None) -> LoopEstimate:
    """Estimate ``C(s)`` (e -> u) and ``P(s)`` (u -> y) from sampled loop signals.

    Parameters
    ----------
    t : array_like, shape (N,)
        Uniform sample times, s.
    e, u, y : array_like, shape (N,)
        Controller input (flow units), command (%) and measured flow.
    estimation : EstimationConfig, optional
        Orders, delays, method and detrending (default: np = 3, nz = 2, no delay, ``oe``).

    Returns
    -------
    LoopEstimate
    """
    est = EstimationConfig() if estimation is None else estimation
    C, wc = _fit("controller model C (e -> u)", t, e, u, est.controller, est)
    P, wp = _fit("plant model P (u -> y)", t, u, y, est.plant, est)
    return LoopEstimate(C=C, P=P, warnings={"C": wc, "P": wp})


def model_doc(fit: TFEstimate, order: ModelOrderConfig, signal: str, msgs: list[str], tol: float) -> dict:
    """One estimated model as ``stability.json`` holds it (``tol``: the integrator snap, rad/s)."""
    den_an, snapped = snap_integrators(fit.den, tol)
    return {
        "signal": signal,
        "n_poles": int(order.n_poles),
        "n_zeros": int(order.n_zeros),
        "iodelay": float(fit.iodelay),
        "num": fit.num.tolist(),
        "den": fit.den.tolist(),
        "den_analysis": den_an.tolist(),
        "snapped_poles": pairs(snapped),
        "poles": pairs(np.roots(fit.den)),
        "zeros": pairs(np.roots(fit.num) if fit.num.size > 1 else []),
        "u0": float(fit.u0),
        "y0": float(fit.y0),
        "fit_percent": float(fit.fit_percent),
        "mse": float(fit.mse),
        "method": fit.method,
        "converged": bool(fit.converged),
        "n_iter": int(fit.n_iter),
        "unstable": bool(np.any(np.roots(fit.den).real > 0)),
        "warnings": list(msgs),
    }


#: A numerator coefficient of ``process_tf`` at most this times the largest is ss2tf's round-off.
ROUND_OFF = 1e-9


def process_tf(plant: PlantConfig) -> tuple[control.TransferFunction, float]:
    """The linear process ``G`` of a plant config (delay-free) and its delay, s."""
    from valve_torchrl.plant.process import process_model

    model, uses_k_and_L = process_model(plant.kind, plant.T)
    G = control.ss2tf(model.A, model.B[:, None], model.C[None, :], np.zeros((1, 1)))
    # ss2tf leaves round-off (~1e-16 relative) where a leading numerator coefficient is zero;
    # kept, it put spurious zeros, some in the right half plane, at ~1e6 rad/s into stability.json
    num = np.asarray(G.num[0][0], dtype=float)
    num = np.where(np.abs(num) <= ROUND_OFF * np.max(np.abs(num)), 0.0, num)
    G = control.tf(np.trim_zeros(num, "f"), G.den[0][0])
    return (plant.k * G, plant.L) if uses_k_and_L else (G, 0.0)


def _coefficients(sys: control.TransferFunction) -> dict[str, list[float]]:
    return {"num": np.ravel(sys.num[0][0]).tolist(), "den": np.ravel(sys.den[0][0]).tolist()}


def analyse_record(
    rec: Mapping[str, np.ndarray], estimation: EstimationConfig, analysis: AnalysisConfig, *,
    plant: PlantConfig, analytic_C: control.TransferFunction | None = None,
    header: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``stability.json`` document of one closed-loop record.

    Parameters
    ----------
    rec : mapping of ndarray, each shape (N,)
        The record sampled every ``estimation.sample_dt``: ``t`` (s), ``e`` (the error the
        controller sees), ``u`` (command, %) and ``y`` (measured flow).
    estimation : EstimationConfig
        Model orders, delays, method and detrending of the two fits.
    analysis : AnalysisConfig
        ``pade_order``, ``integrator_tol`` and ``step_duration`` of the loop analysis.
    plant : PlantConfig
        The plant that ran; its linear process ``G`` is written as ``process`` and, with an
        analytic controller, closes the reference loop ``C_analytic G``.
    analytic_C : control.TransferFunction, optional
        The controller's own ``C(s)`` when it has one (the plain PID), else None.
    header : mapping, optional
        What ran (``controller``, ``excitation``, ``record``), the document's first keys.

    Returns
    -------
    dict
        The document (layout in the module doc).
    """
    est = estimation
    fits = estimate_loop(rec["t"], rec["e"], rec["u"], rec["y"], est)
    record_s = rec["t"].size * est.sample_dt
    tol = analysis.integrator_tol / record_s  # rad/s

    doc: dict[str, Any] = dict(header or {})
    doc.update({
        "estimation": {"method": est.method, "detrend": est.detrend, "initial_state": est.initial_state},
        "analysis": {"pade_order": analysis.pade_order, "integrator_tol": analysis.integrator_tol,
                     "integrator_tol_rad_s": tol, "step_duration": analysis.step_duration},
        "C": model_doc(fits.C, est.controller, "e -> u", fits.warnings["C"], tol),
        "P": model_doc(fits.P, est.plant, "u -> y", fits.warnings["P"], tol),
    })
    G, G_delay = process_tf(plant)
    doc["process"] = {"kind": plant.kind, **_coefficients(G), "iodelay": float(G_delay)}
    doc["analytic_C"] = None if analytic_C is None else _coefficients(analytic_C)

    systems = loop_systems(doc)
    step_T = analysis.step_duration
    doc.update(analyse_open_loop(systems["L"], step_T))
    n = analysis.pade_order
    raw = analyse_loop(fits.C.sys, fits.P.sys, c_delay=fits.C.iodelay, p_delay=fits.P.iodelay,
                       pade_order=n, step_duration=step_T)
    doc["unsnapped"] = {k: raw[k] for k in ("gm", "gm_db", "gm_infinite", "pm_deg", "pm_infinite",
                                            "phase_crossover_rad_s", "gain_crossover_rad_s")}
    doc["unsnapped"]["closed_loop_stable"] = raw["closed_loop"]["stable"]
    if analytic_C is not None:
        doc["analytic_C"].update(analyse_open_loop(systems["L_analytic"], step_T))
        doc["analytic_C"]["process_loop"] = {
            "note": "C_analytic * G, the linear process with the valve ignored",
            **analyse_loop(systems["C_analytic"], G, p_delay=G_delay, pade_order=n, step_duration=step_T),
        }
    Cp, Pp = (control.tf(PAPER[k]["num"], PAPER[k]["den"]) for k in ("C", "P"))
    doc["paper"] = {**PAPER, "margins_of_printed_models": loop_margins(Cp * Pp)}
    return doc
