"""Sweep aggregate: any multirun directory of the train app as a table and a plot.

A sweep (``python -m valve_torchrl.train -m sweep=reward_scale``, or any ``-m`` over keys) leaves
one job directory per point, each with Hydra's ``.hydra/overrides.yaml`` and, when the job
finished, ``training.json``; a failed job leaves ``error.txt`` (``valve_torchrl.train``). This
module

1. reads every job (:func:`find_jobs`): its number, its overrides, its status (``ok``,
   ``failed``, ``unfinished``) and, when ``ok``, the final policy's metrics from
   ``training.json``: the validation step's IAE and valve travel on the last stage's plant, and the final return (mean of the last 50 episodes, unscaled reward);
2. finds the swept keys (:func:`swept_keys`): the overrides whose value differs between jobs,
   ``seed`` aside, which is what the statistics run over;
3. summarises each sweep value (:func:`summarize`): the seeds that finished, the failed ones with
   their error, and per metric the median with a bootstrap confidence interval over seeds
   (``scipy.stats.bootstrap``, percentile method, seeded, as the seeds aggregate);
4. writes ``sweep.json``, ``sweep.md`` and ``sweep.png`` (each metric against the sweep value:
   the seeds as dots, the median and its CI as a bar) into ``<sweep_dir>/aggregate/``.

Values keep the sweep's order (the job numbers), not a sorted one: ``reward=hybrid_x0p01`` ...
``hybrid_clip`` is the order the sweep file gives.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy import stats

from valve_torchrl.analysis.aggregate import (
    BOOTSTRAP_METHOD,
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    CONFIDENCE,
    MIN_BOOTSTRAP_SEEDS,
)
from valve_torchrl.io import atomic_write_json, atomic_write_text

log = logging.getLogger(__name__)

__all__ = ["SWEEP_METRICS", "SweepJob", "find_jobs", "median_ci", "run_sweep_aggregation", "summarize",
           "swept_keys", "write_sweep"]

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


def _job_metrics(doc: Mapping[str, Any]) -> dict[str, float]:
    last = doc["stages"][-1]
    val = last.get("validation") or {}
    objective = doc.get("objective") or {"value": val.get("iae", math.nan)}  # older runs: none
    return {"validation_iae": float(objective["value"]),
            "valve_travel": float(val.get("valve_travel", math.nan)),
            "final_return": float(doc.get("final_return", math.nan))}


def find_jobs(sweep_dir: str | Path) -> list[SweepJob]:
    """Every job directory directly under `sweep_dir` (those with ``.hydra/overrides.yaml``).

    Returns
    -------
    list of SweepJob
        Sorted by job number. Overrides of ``hydra.*`` and ``hydra/...`` are dropped (how a job
        ran, not what it computed).
    """
    jobs = []
    for ov_path in sorted(Path(sweep_dir).glob("*/.hydra/overrides.yaml")):
        run_dir = ov_path.parent.parent
        overrides = {}
        for item in yaml.safe_load(ov_path.read_text()) or []:
            key, _, value = str(item).partition("=")
            key = key.lstrip("+~")
            if not (key.startswith("hydra.") or key.startswith("hydra/")):
                overrides[key] = value
        hydra_yaml = yaml.safe_load((run_dir / ".hydra" / "hydra.yaml").read_text())
        num = int(hydra_yaml["hydra"]["job"]["num"])
        err_path, res_path = run_dir / "error.txt", run_dir / "training.json"
        if res_path.is_file():
            jobs.append(SweepJob(num, run_dir, overrides, "ok", metrics=_job_metrics(json.loads(res_path.read_text()))))
        elif err_path.is_file():
            first = err_path.read_text().splitlines()[0] if err_path.stat().st_size else "unknown error"
            jobs.append(SweepJob(num, run_dir, overrides, "failed", error=first))
        else:
            jobs.append(SweepJob(num, run_dir, overrides, "unfinished"))
    return sorted(jobs, key=lambda j: j.num)


def swept_keys(jobs: Sequence[SweepJob]) -> list[str]:
    """The override keys whose value differs between jobs (or is missing in some), seed aside."""
    keys: list[str] = []
    for j in jobs:
        keys += [k for k in j.overrides if k not in keys]
    return [k for k in keys if k != SEED_KEY and len({j.overrides.get(k) for j in jobs}) > 1]


def median_ci(values: Sequence[float], *, confidence: float = CONFIDENCE, n_resamples: int = BOOTSTRAP_RESAMPLES,
              seed: int = BOOTSTRAP_SEED) -> dict[str, Any]:
    """Median of `values` (NaN skipped) with a bootstrap CI of the median over them.

    Returns
    -------
    dict
        ``{"n", "median", "ci_low", "ci_high", "values"}``. The interval is None with fewer than
        :data:`~valve_torchrl.analysis.aggregate.MIN_BOOTSTRAP_SEEDS` values; with all values equal it is that value (no spread to resample).
    """
    v = np.asarray([x for x in values if x is not None and not math.isnan(x)], dtype=float)
    out: dict[str, Any] = {"n": int(v.size), "median": float(np.median(v)) if v.size else None,
                           "ci_low": None, "ci_high": None, "values": v.tolist()}
    if v.size < MIN_BOOTSTRAP_SEEDS:
        return out
    if np.all(v == v[0]):
        out.update(ci_low=float(v[0]), ci_high=float(v[0]))
        return out
    res = stats.bootstrap((v,), np.median, n_resamples=n_resamples, confidence_level=confidence,
                          method=BOOTSTRAP_METHOD, random_state=np.random.default_rng(seed))
    out.update(ci_low=float(res.confidence_interval.low), ci_high=float(res.confidence_interval.high))
    return out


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


def _cell(m: Mapping[str, Any]) -> str:
    if m["median"] is None:
        return "n/a"
    if m["ci_low"] is None:
        return f"{m['median']:.4g}"
    return f"{m['median']:.4g} [{m['ci_low']:.4g}, {m['ci_high']:.4g}]"


def render_markdown(summary: Mapping[str, Any], title: str = "Sweep") -> str:
    """The sweep table: one row per value, median [CI] over seeds per metric, and the failures."""
    conf = round(100 * summary["confidence"])
    lines = [f"# {title}", "",
             f"Swept: {', '.join(summary['keys']) or '(nothing but seeds)'}; {summary['n_jobs']} jobs, "
             f"{summary['n_failed']} failed. Each cell: median over seeds [{conf} % bootstrap CI of the median]. "
             "Validation IAE and valve travel: the final policy on the fixed validation step of the last "
             "stage's plant; final return: mean of the last 50 training episodes (unscaled reward). "
             "A percentile bootstrap of a median only returns values among the seeds: with 3 seeds the "
             "interval is about their range.", "",
             "| value | seeds | " + " | ".join(label for _, label in SWEEP_METRICS) + " |",
             "|---|---|" + "---|" * len(SWEEP_METRICS)]
    for r in summary["rows"]:
        n_bad = len(r["failed"]) + len(r["unfinished"])
        seeds = f"{len(r['seeds'])}" + (f" (+{n_bad} failed/unfinished)" if n_bad else "")
        lines.append(f"| {r['value']} | {seeds} | " + " | ".join(_cell(r[k]) for k, _ in SWEEP_METRICS) + " |")
    failures = [(r["value"], f) for r in summary["rows"] for f in r["failed"]]
    if failures:
        lines += ["", "Failed jobs:", ""]
        lines += [f"- {value}, seed {f['seed']}: {f['error']} (`{f['dir']}`)" for value, f in failures]
    return "\n".join(lines) + "\n"


def plot_sweep(summary: Mapping[str, Any], path: str | Path, title: str = "Sweep") -> Path:
    """Each metric against the sweep value: seeds as dots, median and CI as a bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary["rows"]
    fig, axes = plt.subplots(1, len(SWEEP_METRICS), figsize=(4.2 * len(SWEEP_METRICS), 4.0), squeeze=False)
    x = np.arange(len(rows))
    for ax, (key, label) in zip(axes[0], SWEEP_METRICS, strict=True):
        for i, r in enumerate(rows):
            m = r[key]
            ax.plot(np.full(len(m["values"]), i), m["values"], "o", color="0.6", ms=4, zorder=1)
            if m["median"] is None:
                continue
            lo = m["median"] if m["ci_low"] is None else m["ci_low"]
            hi = m["median"] if m["ci_high"] is None else m["ci_high"]
            ax.errorbar([i], [m["median"]], yerr=[[m["median"] - lo], [hi - m["median"]]], fmt="s", color="C0",
                        capsize=4, zorder=2)
        ax.set_xticks(x, [r["value"].split("=", 1)[-1] if len(summary["keys"]) == 1 else r["value"] for r in rows],
                      rotation=30, ha="right", fontsize=8)
        finite = [v for r in rows for v in r[key]["values"]]
        if finite and min(finite) > 0 and max(finite) > 20 * min(finite):  # IAE spans decades
            ax.set_yscale("log")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{title}: {', '.join(summary['keys']) or 'seeds'} (median, "
                 f"{round(100 * summary['confidence'])} % CI, seeds as dots)", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_sweep(summary: Mapping[str, Any], out_dir: str | Path, title: str = "Sweep") -> dict[str, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out_dir / "sweep.json", summary)
    atomic_write_text(out_dir / "sweep.md", render_markdown(summary, title))
    return {"json": out_dir / "sweep.json", "md": out_dir / "sweep.md",
            "png": plot_sweep(summary, out_dir / "sweep.png", title)}


def run_sweep_aggregation(sweep_dir: str | Path, out_dir: str | Path | None = None,
                          confidence: float = CONFIDENCE) -> dict[str, Path]:
    """Find, summarise and write one sweep directory; returns the written paths."""
    sweep_dir = Path(sweep_dir)
    jobs = find_jobs(sweep_dir)
    if not jobs:
        raise FileNotFoundError(f"sweep_dir: {sweep_dir} holds no job directories (*/.hydra/overrides.yaml); "
                                "is it a multirun directory of the train app?")
    summary = summarize(jobs, confidence=confidence)
    paths = write_sweep(summary, out_dir or sweep_dir / "aggregate", title=f"Sweep {sweep_dir.name}")
    log.info("sweep aggregate: %d jobs (%d failed) -> %s", len(jobs), summary["n_failed"], paths["md"])
    return paths
