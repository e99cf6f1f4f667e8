"""The evaluation app's work: every case of an experiment, every controller, files and figures.

Layout of a run directory (single-case experiments write the case files at the top):

    trace.csv       t,reference,y,error,u,x,y_true,reference_seen,controller  (long format)
    metrics.json    {controller: {iae, ise, ...}}
    <experiment>.png
    <case>/trace.csv, <case>/metrics.json, <case>/<case>.png     (multi-case experiments)
    metrics.json    {case: {controller: {...}}}                  (multi-case experiments)
    <experiment>_grid.png                                        (multi-case experiments)
"""

from __future__ import annotations

import io
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from valve_torchrl.config import EvaluateConfig, validate_evaluate
from valve_torchrl.controllers import make_controller
from valve_torchrl.io import atomic_write_json, atomic_write_text, guard_fresh
from valve_torchrl.plant.metrics import METRIC_KEYS
from valve_torchrl.simulation import (
    TRACE_COLUMNS,
    make_disturbances,
    make_plant,
    make_reference,
    resolve_device,
    simulate,
)

log = logging.getLogger(__name__)

__all__ = ["RESULT_FILES", "EvaluationCase", "EvaluationPlan", "run_evaluation"]

RESULT_FILES = ("metrics.json", "trace.csv")


@dataclass
class EvaluationCase:
    """One case of an experiment: its typed config and its controllers, in run order."""

    name: str
    cfg: EvaluateConfig
    controllers: dict[str, Any] = field(default_factory=dict)  # name -> typed controller config


@dataclass
class EvaluationPlan:
    """What the evaluate app hands to :func:`run_evaluation` (``entry.evaluation_plan`` builds it)."""

    experiment: str
    cases: list[EvaluationCase]
    multi_case: bool = False  # the experiment has ``cases``: a directory per case and a grid
    figures: bool = True


def _write_trace(path: Path, traces: dict[str, dict[str, np.ndarray]]) -> None:
    buf = io.StringIO()
    buf.write(",".join((*TRACE_COLUMNS, "controller")) + "\n")
    for name, tr in traces.items():
        block = np.column_stack([tr[c][0] for c in TRACE_COLUMNS])
        lines = io.StringIO()
        np.savetxt(lines, block, fmt="%.10g", delimiter=",")
        buf.writelines(f"{line},{name}\n" for line in lines.getvalue().splitlines())
    atomic_write_text(path, buf.getvalue())


def _run_case(case: EvaluationCase, out_dir: Path, title: str) -> dict[str, dict[str, float]]:
    typed = case.cfg
    guard_fresh(out_dir, RESULT_FILES)
    h, device = typed.sim.dt, resolve_device(typed.sim.device)
    traces, metrics = {}, {}
    for name, ctrl_cfg in case.controllers.items():
        plant = make_plant(typed.plant, typed.valve, h, batch=1, device=device)
        controller = make_controller(ctrl_cfg, h, policy=typed.policy, plant=typed.plant)
        result = simulate(
            plant, controller, make_reference(typed.reference), make_disturbances(typed.noise),
            h=h, duration=typed.sim.duration, seed=typed.seed, y0=typed.sim.y0,
            step_response=typed.metrics.step_response, trace_dt=typed.sim.trace_dt,
            segment_steps=typed.sim.segment_steps,
        )
        traces[name] = result.trace
        metrics[name] = {k: float(result.metrics[k][0]) for k in METRIC_KEYS}
        if "settled" in result.metrics:
            metrics[name]["settled"] = bool(result.metrics["settled"][0])
        log.info("%s %s: IAE %.1f, valve travel %.1f", title, name, metrics[name]["iae"],
                 metrics[name]["valve_travel"])
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_trace(out_dir / "trace.csv", traces)
    atomic_write_json(out_dir / "metrics.json", metrics)
    if typed.figures:
        from valve_torchrl.reporting.figures import plot_trace

        zooms = [tuple(z) for z in typed.zooms]
        plot_trace(out_dir / "trace.csv", out_dir / f"{title}.png", title=title, zooms=zooms)
    return metrics


def run_evaluation(plan: EvaluationPlan, out_dir: str | Path) -> dict[str, Any]:
    """Run every case of ``plan`` into ``out_dir``; returns the metrics.

    Every case is checked before any runs, and nothing already in ``out_dir`` is overwritten: a
    directory with results is refused before anything runs.
    """
    out_dir = Path(out_dir)
    guard_fresh(out_dir, RESULT_FILES)
    for case in plan.cases:
        validate_evaluate(case.cfg, case.controllers)
        if plan.multi_case:  # every case before any runs (apps.RunGuard checks the same)
            guard_fresh(out_dir / case.name, RESULT_FILES)
    if not plan.multi_case:
        (case,) = plan.cases
        return _run_case(case, out_dir, plan.experiment)
    results = {case.name: _run_case(case, out_dir / case.name, case.name) for case in plan.cases}
    atomic_write_json(out_dir / "metrics.json", results)
    if plan.figures:
        from valve_torchrl.reporting.figures import plot_case_grid

        plot_case_grid({c.name: out_dir / c.name / "trace.csv" for c in plan.cases},
                       out_dir / f"{plan.experiment}_grid.png", title=plan.experiment)
    return results
