"""Sweep aggregate: the jobs of any train multirun, summarised per sweep value.

A sweep (``python -m valve_torchrl.train -m sweep=reward_scale``, or any ``-m`` over keys) leaves
one job directory per point; :func:`valve_torchrl.reporting.results.find_jobs` reads each into a
:class:`SweepJob`: its number, its overrides, its status (``ok``, ``failed``, ``unfinished``) and,
when ``ok``, the final policy's metrics from ``training.json`` (:func:`job_metrics`). This module

1. finds the swept keys (:func:`swept_keys`): the overrides whose value differs between jobs,
   ``seed`` aside, which is what the statistics run over;
2. summarises each sweep value (:func:`summarize`): the seeds that finished, the failed ones with
   their error, and per metric the median with a bootstrap confidence interval over seeds
   (:func:`valve_torchrl.analysis.statistics.median_ci`, as the seeds aggregate).

``reporting.sweep`` writes the summary as ``sweep.json``, ``sweep.md`` and ``sweep.png``. Values
keep the sweep's order (the job numbers), not a sorted one: ``reward=hybrid_x0p01`` ...
``hybrid_clip`` is the order the sweep file gives.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from valve_torchrl.analysis.statistics import CONFIDENCE, median_ci

__all__ = ["SEED_KEY", "SWEEP_METRICS", "SweepJob", "job_metrics", "summarize", "swept_keys"]

#: (key, label) of the metrics summarised per sweep value.
SWEEP_METRICS = (
    ("validation_iae", "validation IAE"),
    ("valve_travel", "valve travel, %"),
    ("final_return", "final return (last 50 episodes)"),
)
SEED_KEY = "seed"


@dataclass(frozen=True)
class SweepJob:
    """One job of a multirun directory."""

    num: int
    run_dir: Path
    overrides: dict[str, str]
    status: str  # "ok" | "failed" | "unfinished"
    error: str | None = None
    metrics: dict[str, float] = field(default_factory=dict)


def job_metrics(training: Mapping[str, Any]) -> dict[str, float]:
    """The metrics of :data:`SWEEP_METRICS` from a finished job's ``training.json`` content.

    The validation step's IAE (the search objective) and valve travel on the last stage's plant,
    and the final return (mean of the last 50 episodes, unscaled reward); NaN where absent.
    """
    last = training["stages"][-1]
    val = last.get("validation") or {}
    objective = training.get("objective") or {"value": val.get("iae")}  # older runs: none

    def number(v) -> float:  # the JSON writer stores a diverged NaN or inf as null (io.atomic_write_json)
        return math.nan if v is None else float(v)

    return {"validation_iae": number(objective.get("value")), "valve_travel": number(val.get("valve_travel")),
            "final_return": number(training.get("final_return"))}


def swept_keys(jobs: Sequence[SweepJob]) -> list[str]:
    """The override keys whose value differs between jobs (or is missing in some), seed aside."""
    keys: list[str] = []
    for j in jobs:
        keys += [k for k in j.overrides if k not in keys]
    return [k for k in keys if k != SEED_KEY and len({j.overrides.get(k) for j in jobs}) > 1]


def _point(job: SweepJob, keys: Sequence[str]) -> str:
    return ", ".join(f"{k}={job.overrides.get(k, '(default)')}" for k in keys) or "(all jobs)"


def summarize(jobs: Sequence[SweepJob], keys: Sequence[str] | None = None,
              confidence: float = CONFIDENCE) -> dict[str, Any]:
    """Per sweep value: seeds, failures and each metric's median and CI over seeds.

    Returns
    -------
    dict
        ``{"keys", "confidence", "n_jobs", "n_failed", "rows": [{"value", "seeds", "failed":
        [{"seed", "error", "dir"}], "unfinished", <metric>: median_ci(...)}]}``, rows in the
        sweep's order.
    """
    keys = swept_keys(jobs) if keys is None else list(keys)
    rows: dict[str, dict[str, Any]] = {}
    groups: dict[str, list[SweepJob]] = {}
    for j in jobs:
        groups.setdefault(_point(j, keys), []).append(j)
    for value, group in groups.items():
        ok = [j for j in group if j.status == "ok"]
        row: dict[str, Any] = {
            "value": value,
            "seeds": [j.overrides.get(SEED_KEY, "(default)") for j in ok],
            "failed": [{"seed": j.overrides.get(SEED_KEY, "(default)"), "error": j.error, "dir": str(j.run_dir)}
                       for j in group if j.status == "failed"],
            "unfinished": [str(j.run_dir) for j in group if j.status == "unfinished"],
        }
        for key, _ in SWEEP_METRICS:
            row[key] = median_ci([j.metrics[key] for j in ok], confidence=confidence)
        rows[value] = row
    return {"keys": keys, "confidence": confidence, "n_jobs": len(jobs),
            "n_failed": sum(j.status == "failed" for j in jobs), "rows": list(rows.values())}
