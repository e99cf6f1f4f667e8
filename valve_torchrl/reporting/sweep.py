"""A sweep's summary rendered: ``sweep.json``, ``sweep.md`` and ``sweep.png`` in ``<sweep_dir>/aggregate/``.

:func:`run_sweep_aggregation` reads the jobs of any train multirun
(:func:`valve_torchrl.reporting.results.find_jobs`), summarises them per sweep value
(:func:`valve_torchrl.analysis.sweep.summarize`) and writes the table
(:func:`render_markdown`), the JSON and the figure
(:func:`valve_torchrl.reporting.figures.plot_sweep`: each metric against the sweep value, the
seeds as dots, the median and its CI as a bar).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from valve_torchrl.analysis.statistics import CONFIDENCE
from valve_torchrl.analysis.sweep import SWEEP_METRICS, summarize
from valve_torchrl.io import atomic_write_json, atomic_write_text
from valve_torchrl.reporting.results import find_jobs
from valve_torchrl.reporting.tables import ci_cell, code, heading, markdown_table, over_seeds

log = logging.getLogger(__name__)

__all__ = ["render_markdown", "run_sweep_aggregation", "write_sweep"]


def render_markdown(summary: Mapping[str, Any], title: str = "Sweep") -> str:
    """The sweep table: one row per value, median [CI] over seeds per metric, and the failures."""
    conf = round(100 * summary["confidence"])
    lines = heading(1, title) + [
        f"Swept: {', '.join(summary['keys']) or '(nothing but seeds)'}; {summary['n_jobs']} jobs, "
        f"{summary['n_failed']} failed. Each cell: median over seeds [{conf} % bootstrap CI of the median]. "
        "Validation IAE and valve travel: the final policy on the fixed validation step of the last "
        "stage's plant; final return: mean of the last 50 training episodes (unscaled reward). "
        "A percentile bootstrap of a median only returns values among the seeds: with 3 seeds the "
        "interval is about their range. A cell marked (k/n): over the k of the n finished seeds with a "
        "value (a diverged seed's NaN is left out of the median, not counted as a value).", ""]
    rows = []
    for r in summary["rows"]:
        n_bad = len(r["failed"]) + len(r["unfinished"])
        n = len(r["seeds"])
        seeds = f"{n}" + (f" (+{n_bad} failed/unfinished)" if n_bad else "")
        rows.append([r["value"], seeds, *(over_seeds(ci_cell(r[k]["median"], r[k]["ci_low"], r[k]["ci_high"]), r[k], n)
                                          for k, _ in SWEEP_METRICS)])
    lines += markdown_table(["value", "seeds", *(label for _, label in SWEEP_METRICS)], rows)
    failures = [(r["value"], f) for r in summary["rows"] for f in r["failed"]]
    if failures:
        lines += ["Failed jobs:", ""]
        lines += [f"- {value}, seed {f['seed']}: {code(f['error'])} ({code(f['dir'])})" for value, f in failures]
    return "\n".join(lines).rstrip() + "\n"


def write_sweep(summary: Mapping[str, Any], out_dir: str | Path, title: str = "Sweep") -> dict[str, Path]:
    """Write ``sweep.json``, ``sweep.md`` and ``sweep.png`` into `out_dir`; returns their paths."""
    from valve_torchrl.reporting.figures import plot_sweep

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
