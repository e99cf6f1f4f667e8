"""The frontier app's work: a family of PI/PID controllers in one batched run, and its front.

The family's members are the paper's PID structure (``controller=pid``: parallel form with the
derivative filter ``frontier.N``, run every simulator step, no saturation) with per-member gains:

- ``pi``: ``(Kp, Ki)``, ``Kd = 0``;
- ``pid``: ``(Kp, Ki, Kd)``;
- ``simc``: the SIMC PI of ``tau_c`` on the plant's FOPTD model (``controllers.tuning``).

The parameter set is the Cartesian product of the family's ``frontier.grid`` lists, or
``frontier.samples`` scrambled-Sobol points (``scipy.stats.qmc``) within ``frontier.bounds``
(Kp, Ki and tau_c in log space, Kd linear). All members run as **one batched run** of the loop
engine (``simulation.simulate``, the batch is the parameter set) with ``shared_noise``: every member
sees the one noise realisation that a single run with the same seed sees, so a member's metrics are
the single-controller run's (to rounding: the engine commits its chunks at the first slip of any
valve of the batch, so the summation order differs; at a stick-slip threshold such a rounding
difference can flip one slip, which moves that member's metrics by up to about 1e-4 relative).

Then the named controllers run alone through the same ``simulate`` with the same seed: the
``frontier.named`` controller options (default the paper's PID and Capaci), the SIMC family over
``frontier.simc_tau_c`` (one more batched run), and every ``policies=[...]`` file.

Run directory (``run_frontier``): ``frontier.json`` (``points``, ``front_travel``,
``front_reversals``, ``named``), ``frontier.csv`` (one row per member) and ``frontier.png``.
Nothing already there is overwritten, and bad input is refused before anything runs or is written.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from valve_torchrl.analysis.frontier import distance_to_front, front_of, non_dominated
from valve_torchrl.config import (
    FrontierConfig,
    FrontierSpecConfig,
    PIDConfig,
    PolicyControllerConfig,
    check_device,
    check_multiple,
    check_numbers,
    require,
    validate_noise,
    validate_physics,
)
from valve_torchrl.controllers import make_controller
from valve_torchrl.controllers.pid import PID
from valve_torchrl.controllers.tuning import plant_foptd, simc_pi
from valve_torchrl.io import atomic_write_json, atomic_write_text, guard_fresh
from valve_torchrl.plant.metrics import METRIC_KEYS
from valve_torchrl.simulation import (
    make_disturbances,
    make_plant,
    make_reference,
    resolve_device,
    simulate,
)

log = logging.getLogger(__name__)

__all__ = ["FAMILIES", "RESULT_FILES", "FrontierPlan", "evaluate_gains", "members", "run_frontier",
           "validate_frontier"]

RESULT_FILES = ("frontier.json", "frontier.csv", "frontier.png")

# family -> the parameters it varies, in column order
FAMILIES = {"pi": ("Kp", "Ki"), "pid": ("Kp", "Ki", "Kd"), "simc": ("tau_c",)}
LOG_SAMPLED = ("Kp", "Ki", "tau_c")  # positive scales: sampled uniformly in log10 within bounds


@dataclass
class FrontierPlan:
    """What the frontier app hands to :func:`run_frontier` (``entry.frontier_plan`` builds it):
    the typed config and the ``frontier.named`` controller options, typed in its order."""

    cfg: FrontierConfig
    named: dict[str, Any] = field(default_factory=dict)  # name -> typed controller config


# ----------------------------------------------------------------------------- validation
def validate_frontier(cfg: FrontierConfig) -> None:
    """Every check of a frontier config that needs no simulation; a ``ConfigError`` naming the key.

    The sign rules of the family's parameters (``Kp >= 0``, ``Ki > 0``, ``tau_c > 0``, in the grid and
    the bounds) are their ranges in ``config.ranges``, checked by ``check_numbers`` with every key.
    """
    check_numbers(cfg)
    validate_physics(cfg.plant, cfg.valve, cfg.sim.dt)
    validate_noise(cfg.noise, cfg.sim.dt)
    check_multiple(cfg.sim.duration, cfg.sim.dt, "sim.duration")
    check_device(cfg.sim.device, "sim.device")
    require(cfg.reference.kind in ("steps", "linear"), "reference.kind", "'steps' or 'linear'", cfg.reference.kind)
    require(not cfg.cases, "cases", "empty: the frontier runs single-case experiments (give the case's "
            "overrides on the command line instead)", sorted(cfg.cases))
    spec = cfg.frontier
    require(spec.family in FAMILIES, "frontier.family", f"one of {sorted(FAMILIES)}", spec.family)
    names = FAMILIES[spec.family]
    if spec.samples is None:
        for name in names:
            values = getattr(spec.grid, name)
            require(len(values) > 0, f"frontier.grid.{name}", f"a non-empty list for family {spec.family!r}", values)
    else:
        for name in names:
            b = getattr(spec.bounds, name)
            require(len(b) == 2 and b[0] < b[1], f"frontier.bounds.{name}", "[low, high] with finite low < high", b)
    for i, path in enumerate(cfg.policies):
        require(Path(path).is_file(), f"policies[{i}]", "an existing policy.pt file", path)


# -------------------------------------------------------------------------------- members
def members(spec: FrontierSpecConfig, seed: int) -> dict[str, np.ndarray]:
    """The parameter set: ``{name: (n,)}`` for the family's parameters (grid or samples)."""
    names = FAMILIES[spec.family]
    if spec.samples is None:
        grid = list(itertools.product(*(map(float, getattr(spec.grid, n)) for n in names)))
        table = np.asarray(grid, dtype=float).reshape(len(grid), len(names))
    else:
        from scipy.stats import qmc

        unit = qmc.Sobol(d=len(names), scramble=True, seed=seed).random(spec.samples)
        cols = []
        for j, name in enumerate(names):
            lo, hi = map(float, getattr(spec.bounds, name))
            if name in LOG_SAMPLED:
                cols.append(10.0 ** (math.log10(lo) + unit[:, j] * (math.log10(hi) - math.log10(lo))))
            else:
                cols.append(lo + unit[:, j] * (hi - lo))
        table = np.stack(cols, 1)
    return {name: table[:, j].copy() for j, name in enumerate(names)}


def member_gains(family: str, params: dict[str, np.ndarray], model) -> dict[str, np.ndarray]:
    """``Kp``, ``Ki``, ``Kd`` per member (shape ``(n,)`` each) of a family's parameters."""
    if family == "simc":
        gains = np.array([simc_pi(model.k, model.T, model.L, t, key="frontier.grid.tau_c") for t in params["tau_c"]])
        return {"Kp": gains[:, 0], "Ki": gains[:, 1], "Kd": gains[:, 2]}
    n = len(next(iter(params.values())))
    return {"Kp": params["Kp"], "Ki": params["Ki"], "Kd": params.get("Kd", np.zeros(n))}


# ----------------------------------------------------------------------------- simulation
def _sim_kwargs(cfg: FrontierConfig) -> dict[str, Any]:
    return dict(h=cfg.sim.dt, duration=cfg.sim.duration, seed=cfg.seed, y0=cfg.sim.y0,
                step_response=cfg.metrics.step_response)


def _metrics_rows(metrics: dict[str, np.ndarray]) -> list[dict[str, float]]:
    n = len(metrics["iae"])
    return [{k: float(metrics[k][i]) for k in METRIC_KEYS} for i in range(n)]


def evaluate_gains(cfg: FrontierConfig, Kp, Ki, Kd) -> dict[str, np.ndarray]:
    """SPEC metrics of PID members with per-member gains, in one batched run; each ``(n,)``.

    The members are ``PIDConfig`` with these gains, ``N = frontier.N`` and ``dt = sim.dt``; every
    member sees the noise realisation of a single run with ``seed`` (``simulate(shared_noise=True)``).
    """
    h, device = cfg.sim.dt, resolve_device(cfg.sim.device)
    B = len(Kp)
    base = PIDConfig(N=cfg.frontier.N, dt=h)
    controller = PID(np.asarray(Kp, float), np.asarray(Ki, float), np.asarray(Kd, float), base.N, base.dt,
                     base.saturate, base.anti_windup, base.u_min, base.u_max)
    check_multiple(controller.dt, h, "controller.dt")
    result = simulate(make_plant(cfg.plant, cfg.valve, h, batch=B, device=device), controller,
                      make_reference(cfg.reference), make_disturbances(cfg.noise), **_sim_kwargs(cfg),
                      segment_steps=batch_segment_steps(B, cfg.sim.segment_steps, cfg.frontier.max_elements),
                      shared_noise=True, trace=False)
    return result.metrics


# Steps per segment of a large batched run: each step reads and writes a column of the segment's
# (B, segment) blocks, and short segments keep those blocks in cache (measured on the 1024-member
# PI grid of Expt-2: 10-20 % faster than 3,900-step segments; below 32 steps the per-segment work
# shows). The engine's own chunking stays: with max_chunk = 1 (no speculation) it was slower.
BATCH_SEGMENT = 128
LARGE_BATCH = 64


def batch_segment_steps(batch: int, segment_steps: int, max_elements: int) -> int:
    """Segment length of a batched run: at most ``max_elements / batch`` steps (memory), and
    ``BATCH_SEGMENT`` for batches above ``LARGE_BATCH``."""
    cap = BATCH_SEGMENT if batch > LARGE_BATCH else segment_steps
    return max(1, min(segment_steps, max_elements // batch, cap))


def evaluate_single(cfg: FrontierConfig, controller) -> dict[str, float]:
    """SPEC metrics of one controller alone (the evaluation app's ``simulate`` call, ``B = 1``), a
    fresh one (``make_controller``: nothing has run it)."""
    h, device = cfg.sim.dt, resolve_device(cfg.sim.device)
    result = simulate(make_plant(cfg.plant, cfg.valve, h, batch=1, device=device), controller,
                      make_reference(cfg.reference), make_disturbances(cfg.noise), **_sim_kwargs(cfg),
                      segment_steps=cfg.sim.segment_steps, trace=False)
    return _metrics_rows(result.metrics)[0]


# ------------------------------------------------------------------------------- the run
def _policy_meta(path: str, index: int) -> dict[str, Any]:
    """A policy's label, and its training arm and seed when its training run says (the
    ``training.json`` beside a ``policy.pt``: ``curriculum`` and ``seed``), so that the figure can
    mark the seeds of one arm alike. Without one, the label is the file's folder and name."""
    p = Path(path)
    try:
        doc = json.loads((p.parent / "training.json").read_text())
        arm, seed = str(doc["curriculum"]), int(doc["seed"])
    except (OSError, ValueError, KeyError, TypeError):
        label = f"policy {index}: {p.parent.name}/{p.name}" if p.parent.name else f"policy {index}: {p.name}"
        return {"label": label, "arm": None, "seed": None}
    return {"label": f"{arm} s{seed}", "arm": arm, "seed": seed}


def _write_csv(path: Path, points: list[dict[str, Any]], columns: list[str]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in points:
        writer.writerow({k: ("" if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()})
    atomic_write_text(path, buf.getvalue())


def run_frontier(plan: FrontierPlan, out_dir: str | Path) -> dict[str, Any]:
    """Run a frontier plan into ``out_dir``; returns the content of ``frontier.json``.

    Refused before anything runs (and nothing is written) on bad input or when ``out_dir`` already
    holds results.
    """
    out_dir = Path(out_dir)
    typed = plan.cfg
    validate_frontier(typed)
    guard_fresh(out_dir, RESULT_FILES)
    if typed.threads:  # 1 by default: on 2 shared cores a second thread spin-waits more than it helps
        torch.set_num_threads(typed.threads)
    spec = typed.frontier
    model = plant_foptd(typed.plant.kind, typed.plant.k, typed.plant.T, typed.plant.L)
    named_cfgs = plan.named
    # Each policy file is loaded (and its input and output shapes checked) before the batch runs, so a
    # corrupt or mismatched one is refused at once, not after the members' simulation.
    policy_ctrls = [make_controller(PolicyControllerConfig(name=f"policy_{i}", path=path, dt=None), typed.sim.dt,
                                    plant=typed.plant) for i, path in enumerate(typed.policies)]

    # Create the members and run them in one batch
    params = members(spec, typed.seed)
    gains = member_gains(spec.family, params, model)
    t0 = time.perf_counter()
    metrics = evaluate_gains(typed, gains["Kp"], gains["Ki"], gains["Kd"])
    batch_s = time.perf_counter() - t0
    n = len(gains["Kp"])
    log.info("%s: %d %s members in %.1f s", typed.experiment, n, spec.family, batch_s)

    # The fronts
    front_travel = non_dominated(metrics["iae"], metrics["valve_travel"])
    front_reversals = non_dominated(metrics["iae"], metrics["valve_reversals"])
    on_travel, on_rev = set(front_travel.tolist()), set(front_reversals.tolist())
    points = []
    for i in range(n):
        row = {name: float(v[i]) for name, v in params.items()}
        row.update({k: float(v[i]) for k, v in gains.items()})
        row.update({k: float(metrics[k][i]) for k in METRIC_KEYS})
        row.update(on_front_travel=i in on_travel, on_front_reversals=i in on_rev)
        points.append(row)
    travel_front = front_of(metrics["iae"], metrics["valve_travel"])

    # The named controllers, alone, with the same noise
    def placed(m: dict[str, float]) -> dict[str, Any]:
        return {**m, "distance": distance_to_front(travel_front, m["iae"], m["valve_travel"])}

    named: dict[str, Any] = {}
    for name, ctrl_cfg in named_cfgs.items():
        named[name] = placed(evaluate_single(typed, make_controller(ctrl_cfg, typed.sim.dt, plant=typed.plant)))
        log.info("%s %s: IAE %.1f, valve travel %.1f", typed.experiment, name, named[name]["iae"],
                 named[name]["valve_travel"])
    if spec.simc_tau_c:
        simc = member_gains("simc", {"tau_c": np.asarray(spec.simc_tau_c, float)}, model)
        sm = evaluate_gains(typed, simc["Kp"], simc["Ki"], simc["Kd"])
        named["simc"] = [placed({"tau_c": float(t), "Kp": float(simc["Kp"][j]), "Ki": float(simc["Ki"][j]),
                                 **_metrics_rows(sm)[j]}) for j, t in enumerate(spec.simc_tau_c)]
    for i, (path, ctrl) in enumerate(zip(typed.policies, policy_ctrls, strict=True)):
        m = evaluate_single(typed, ctrl)
        named[f"policy_{i}"] = {"path": path, **_policy_meta(path, i), **placed(m)}

    result = {
        "experiment": typed.experiment,
        "family": spec.family,
        "parameters": list(FAMILIES[spec.family]),
        "mode": "grid" if spec.samples is None else f"sobol samples ({spec.samples})",
        "seed": typed.seed,
        "sim": {"dt": typed.sim.dt, "duration": typed.sim.duration},
        "foptd_model": {"k": model.k, "T": model.T, "L": model.L},
        "n_members": n,
        "batch_wall_s": batch_s,
        "interpolation": "front IAE at a travel: linear in log10(travel) between front points; the last "
                         "point's IAE above the largest travel; NaN below the smallest",
        "points": points,
        "front_travel": front_travel.tolist(),
        "front_reversals": front_reversals.tolist(),
        "named": named,
    }
    # Write the results (the figure reads the JSON back: it can be rebuilt alone). frontier.json comes
    # last, by a rename: it is the file that says the run is finished (make's reproduce-frontier
    # skips an experiment that has it, and clears the other files of one that has not, after a kill).
    columns = [*params, *(k for k in gains if k not in params), *METRIC_KEYS, "on_front_travel", "on_front_reversals"]
    _write_csv(out_dir / "frontier.csv", points, columns)
    partial = out_dir / ".frontier.partial.json"
    atomic_write_json(partial, result)
    if typed.figures:
        from valve_torchrl.reporting.frontier_figure import plot_frontier

        plot_frontier(partial, out_dir / "frontier.png", title=typed.experiment)
    partial.replace(out_dir / "frontier.json")
    return result
