"""The stability app's work: excite and record the loop, analyse the record, write the results.

``python -m valve_torchrl.stability`` composes ``conf/stability.yaml`` and calls
:func:`run_stability`, which

1. validates the config (:func:`validate_stability`; every bad value is refused, naming its key,
   before anything runs or is written);
2. runs the closed loop on an exciting reference -- the composed ``reference=`` group (the
   benchmark waveform by default) or a seeded random-level staircase
   (:func:`valve_torchrl.analysis.excitation.prbs_reference`) -- through the project's one
   simulator, sampled every ``estimation.sample_dt`` (:func:`record_loop`);
3. analyses the record (:func:`valve_torchrl.analysis.stability.analyse_record`: the fits of
   ``C`` and ``P``, the margins, the closed loop);
4. writes ``stability.json`` and ``stability_data.npz`` and, with ``figures=true``, the figures of
   :mod:`valve_torchrl.reporting.stability_figures`.
"""

from __future__ import annotations

import dataclasses
import io
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from valve_torchrl.analysis.excitation import prbs_reference
from valve_torchrl.analysis.stability import PAPER, analyse_record
from valve_torchrl.analysis.tfest import INITIAL_STATES
from valve_torchrl.config import (
    CapaciConfig,
    ConfigError,
    ModelOrderConfig,
    PIDConfig,
    StabilityConfig,
    check_device,
    check_multiple,
    check_numbers,
    require,
    validate_controller,
    validate_noise,
    validate_physics,
)
from valve_torchrl.controllers import controller_config, make_controller
from valve_torchrl.io import atomic_write_bytes, atomic_write_json, guard_fresh
from valve_torchrl.plant.signals import Waveform
from valve_torchrl.reporting.stability_figures import FIGURE_FILES, plot_stability
from valve_torchrl.simulation import (
    make_disturbances,
    make_plant,
    make_reference,
    resolve_device,
    simulate,
)

log = logging.getLogger(__name__)

__all__ = ["EXCITATIONS", "RESULT_FILES", "excitation_reference", "record_loop", "run_stability",
           "validate_stability"]

RESULT_FILES = ("stability.json", "stability_data.npz")
EXCITATIONS = ("reference", "prbs")


# -------------------------------------------------------------------------- validation
def _n_samples(duration: float, sim_dt: float, sample_dt: float) -> int:
    """Rows of a trace decimated to ``sample_dt`` (rows at steps 0, every, 2 every, ...)."""
    n_steps = check_multiple(duration, sim_dt, "sim.duration")
    every = check_multiple(sample_dt, sim_dt, "estimation.sample_dt")
    return -(-n_steps // every)


def validate_stability(cfg: StabilityConfig, controller=None) -> None:
    """Every check of a stability config; raises ``ConfigError`` naming the key and its range.

    ``controller`` is the typed controller config to analyse (default: ``cfg.controller``).
    """
    check_numbers(cfg)  # every numeric key's own range (config.ranges)
    validate_physics(cfg.plant, cfg.valve, cfg.sim.dt)
    validate_noise(cfg.noise, cfg.sim.dt)
    check_device(cfg.sim.device, "sim.device")
    controller = cfg.controller if controller is None else controller
    if dataclasses.is_dataclass(controller):
        validate_controller(controller, cfg.sim.dt)
    est = cfg.estimation
    n = _n_samples(cfg.sim.duration, cfg.sim.dt, est.sample_dt)
    require(est.method in ("oe", "srivc"), "estimation.method", "'oe' or 'srivc'", est.method)
    require(est.detrend in ("initial", "none"), "estimation.detrend", "'initial' or 'none'", est.detrend)
    require(est.initial_state in INITIAL_STATES, "estimation.initial_state", f"one of {INITIAL_STATES}",
            est.initial_state)
    record = n * est.sample_dt
    for which in ("controller", "plant"):
        order: ModelOrderConfig = getattr(est, which)
        key = f"estimation.{which}"
        require(order.n_zeros <= order.n_poles, f"{key}.n_zeros",
                 f"<= {key}.n_poles = {order.n_poles} (a proper model)", order.n_zeros)
        require(order.iodelay < 0.5 * record, f"{key}.iodelay",
                 f">= 0 s and shorter than half the record ({0.5 * record:g} s)", order.iodelay)
        need = 10 * (order.n_poles + order.n_zeros + 1)
        require(n >= need, "sim.duration", f"long enough for {need} samples of estimation.sample_dt "
                 f"= {est.sample_dt} s ({key} has {order.n_poles + order.n_zeros + 1} parameters)",
                 cfg.sim.duration)
    require(cfg.excitation in EXCITATIONS, "excitation", f"one of {EXCITATIONS}", cfg.excitation)
    if cfg.excitation == "reference":
        require(cfg.reference.kind in ("steps", "linear"), "reference.kind", "'steps' or 'linear'",
                 cfg.reference.kind)
    else:
        p = cfg.prbs
        require(p.high > p.low, "prbs.high", f"> prbs.low = {p.low}", p.high)
        require(p.min_dwell >= est.sample_dt, "prbs.min_dwell",
                 f">= estimation.sample_dt = {est.sample_dt} s", p.min_dwell)
        q = est.sample_dt
        require(math.floor(p.max_dwell / q + 1e-9) >= math.ceil(p.min_dwell / q - 1e-9), "prbs.max_dwell",
                 f">= prbs.min_dwell = {p.min_dwell} s, with a whole multiple of estimation.sample_dt "
                 "between them", p.max_dwell)
        require(p.start is None or p.low <= p.start <= p.high, "prbs.start",
                 f"null or in [prbs.low, prbs.high] = [{p.low}, {p.high}]", p.start)


# ------------------------------------------------------------------ excitation + record
def excitation_reference(cfg: StabilityConfig) -> Waveform:
    """The reference the loop is excited with: the ``reference`` group or the ``prbs`` block."""
    if cfg.excitation == "prbs":
        p = cfg.prbs
        return prbs_reference(
            p.low, p.high, p.min_dwell, p.max_dwell, cfg.sim.duration,
            cfg.seed if p.seed is None else p.seed, quantum=cfg.estimation.sample_dt, start=p.start,
        )
    return make_reference(cfg.reference)


def record_loop(cfg: StabilityConfig, controller_cfg, reference: Waveform | None = None) -> dict[str, np.ndarray]:
    """Run the closed loop and sample it every ``estimation.sample_dt``.

    Parameters
    ----------
    cfg : StabilityConfig
        Plant, valve, noise, simulation and estimation settings (validated by the caller).
    controller_cfg
        A typed controller config (``PIDConfig``, ``PolicyControllerConfig``, ...).
    reference : Waveform, optional
        The clean reference; default :func:`excitation_reference`.

    Returns
    -------
    dict of ndarray, each shape (N,)
        ``t`` (s), ``reference`` and ``reference_seen`` (flow), ``y`` (measured flow),
        ``y_true`` (process output), ``u`` (command, %), ``x`` (valve position, %) and
        ``e = reference_seen - y`` (the error the controller sees).
    """
    h = cfg.sim.dt
    reference = excitation_reference(cfg) if reference is None else reference
    plant = make_plant(cfg.plant, cfg.valve, h, batch=1, device=resolve_device(cfg.sim.device))
    controller = make_controller(controller_cfg, h, policy=cfg.policy)
    res = simulate(
        plant, controller, reference, make_disturbances(cfg.noise), h=h, duration=cfg.sim.duration,
        seed=cfg.seed, y0=cfg.sim.y0, trace_dt=cfg.estimation.sample_dt,
        segment_steps=cfg.sim.segment_steps,
    )
    keep = ("t", "reference", "reference_seen", "y", "y_true", "u", "x")
    rec = {k: np.asarray(res.trace[k][0], dtype=float) for k in keep}
    rec["e"] = rec["reference_seen"] - rec["y"]
    return rec


# ----------------------------------------------------------------------------- the run
def _typed(cfg_or_typed) -> tuple[StabilityConfig, Any]:
    """(typed config, typed controller config) from a composed DictConfig or a StabilityConfig."""
    if isinstance(cfg_or_typed, DictConfig):
        typed = OmegaConf.to_object(cfg_or_typed)
        node = cfg_or_typed.controller
        ctrl = None if node is None else controller_config(OmegaConf.to_container(node, resolve=True))
    elif isinstance(cfg_or_typed, StabilityConfig):
        typed, ctrl = cfg_or_typed, cfg_or_typed.controller
        if isinstance(ctrl, dict | DictConfig):
            ctrl = controller_config(ctrl)
    else:
        raise TypeError(f"run_stability needs a DictConfig or StabilityConfig, got {type(cfg_or_typed).__name__}")
    if ctrl is None:
        raise ConfigError("controller must be set (controller=pid|ddpg|capaci|open_loop), got None")
    return typed, ctrl


def _write_npz(path: Path, rec: dict[str, np.ndarray]) -> None:
    buf = io.BytesIO()
    np.savez(buf, **rec)
    atomic_write_bytes(path, buf.getvalue())


def run_stability(cfg_or_typed: DictConfig | StabilityConfig, out_dir: str | Path) -> dict[str, Any]:
    """Record, estimate and analyse the loop; write ``stability.json``, the npz and the figures.

    Parameters
    ----------
    cfg_or_typed : DictConfig or StabilityConfig
        The composed ``stability`` config, or a typed one (its ``controller`` a typed controller
        config or a mapping with a ``kind``).
    out_dir : str or Path
        Run directory. One that already holds results is refused before anything runs.

    Returns
    -------
    dict
        The content of ``stability.json`` (layout in :mod:`valve_torchrl.analysis.stability`).

    Raises
    ------
    ConfigError
        A config value out of range (the message names the key).
    RunDirError
        `out_dir` already holds results.
    """
    out_dir = Path(out_dir)
    guard_fresh(out_dir, RESULT_FILES + FIGURE_FILES)
    cfg, ctrl_cfg = _typed(cfg_or_typed)
    validate_stability(cfg, ctrl_cfg)
    est = cfg.estimation

    reference = excitation_reference(cfg)
    rec = record_loop(cfg, ctrl_cfg, reference)
    header = {
        "controller": {"name": getattr(ctrl_cfg, "name", None), "kind": getattr(ctrl_cfg, "kind", None),
                       "dt": getattr(ctrl_cfg, "dt", None)},
        "excitation": {"kind": cfg.excitation,
                       "name": cfg.reference.name if cfg.excitation == "reference" else "prbs",
                       "times": list(reference.times), "values": list(reference.values),
                       "scale": reference.scale, "waveform": reference.kind},
        "record": {"sample_dt": est.sample_dt, "n_samples": int(rec["t"].size),
                   "duration_s": rec["t"].size * est.sample_dt, "sim_dt": cfg.sim.dt, "seed": cfg.seed,
                   "noise": cfg.noise.name},
    }
    # The analytic C(s) exists for the plain PID (the Capaci compensator adds nonlinear moves).
    analytic = isinstance(ctrl_cfg, PIDConfig) and not isinstance(ctrl_cfg, CapaciConfig)
    analytic_C = make_controller(ctrl_cfg, cfg.sim.dt).transfer_function() if analytic else None
    doc = analyse_record(rec, est, cfg.analysis, plant=cfg.plant, analytic_C=analytic_C, header=header)

    out_dir.mkdir(parents=True, exist_ok=True)
    _write_npz(out_dir / "stability_data.npz", rec)
    atomic_write_json(out_dir / "stability.json", doc)
    for m in ("C", "P"):
        if doc[m]["snapped_poles"]:
            log.info("%s: poles %s slower than the record resolves are integrators in the analysis",
                     m, doc[m]["snapped_poles"])
    _log_summary(doc)
    if cfg.figures:
        plot_stability(out_dir)
    return doc


def _margins_text(m: dict[str, Any]) -> str:
    gm = ("GM inf (no phase crossover)" if m["gm_infinite"]
          else f"GM {m['gm_db']:.3g} dB at {m['phase_crossover_rad_s']:.3g} rad/s")
    pm = ("PM inf (no gain crossover)" if m["pm_infinite"]
          else f"PM {m['pm_deg']:.3g} deg at {m['gain_crossover_rad_s']:.3g} rad/s")
    return f"{gm}, {pm}, closed loop {'stable' if m['closed_loop']['stable'] else 'UNSTABLE'}"


def _log_summary(doc: dict[str, Any]) -> None:
    log.info("C fit %.2f %% (MSE %.4g); P fit %.2f %% (MSE %.4g); paper P fit %.2f %% (MSE %.4f)",
             doc["C"]["fit_percent"], doc["C"]["mse"], doc["P"]["fit_percent"], doc["P"]["mse"],
             PAPER["plant_fit_percent"], PAPER["plant_mse"])
    log.info("C*P: %s; paper GM %.1f dB, PM %.1f deg", _margins_text(doc), PAPER["gm_db"], PAPER["pm_deg"])
    a = doc.get("analytic_C")
    if a:
        log.info("C_analytic*P: %s", _margins_text(a))
