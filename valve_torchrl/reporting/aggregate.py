"""The seeds aggregate rendered: ``aggregate.json`` and ``aggregate.md``, and their sections.

:func:`write_seeds_aggregate` reads a seeds study from disk
(:func:`valve_torchrl.reporting.results.load_seeds_study`), summarises it
(:func:`valve_torchrl.analysis.aggregate.aggregate`) and writes the summary as JSON and as
Markdown. The report embeds the same sections one heading level down, from the JSON
(:func:`render_sections`), so the two never drift apart. Each section is one function of
:data:`SECTIONS`; a new one is one entry (issue 13's distance to the tracking-wear front is
``_front``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from valve_torchrl.analysis.aggregate import ALL_EXPERIMENTS, ARM_PAIRS, aggregate
from valve_torchrl.formatting import fmt_number
from valve_torchrl.io import atomic_write_json, atomic_write_text
from valve_torchrl.reporting.results import load_seeds_study
from valve_torchrl.reporting.tables import (
    ci_cell,
    figure,
    heading,
    iqr_cell,
    markdown_table,
    range_cell,
)

log = logging.getLogger(__name__)

__all__ = ["METRIC_LABELS", "SECTIONS", "TITLE", "render_markdown", "render_sections", "write_aggregate",
           "write_seeds_aggregate"]

TITLE = "Seeds aggregate"
METRIC_LABELS = {"iae": "IAE", "settling_time_s": "settling time (s)", "overshoot_pct": "overshoot (%)",
                 "valve_travel": "valve travel"}


def _label(metric: str) -> str:
    return METRIC_LABELS.get(metric, metric)


def _intro(agg: Mapping[str, Any], level: int, md_dir: Path | None = None) -> list[str]:
    return ["Each final policy of the seeds study on the nominal plant, beside the PID. Cells: "
            "median [25th, 75th percentile] over seeds; \"beats PID\": seeds with a lower IAE "
            "than the PID's.", ""]


def _experiment_tables(agg: Mapping[str, Any], level: int, md_dir: Path | None = None) -> list[str]:
    lines = []
    for expt in agg["experiments"]:
        lines += heading(level, f"`{expt}`")
        rows = []
        for arm, a in agg["arms"].items():
            e = a["experiments"][expt]
            bp = e["beats_pid"]
            beats = "n/a" if bp["count"] is None else f"{bp['count']}/{bp['n']}"
            rows.append([arm, str(len(a["seeds"])), *(iqr_cell(e["metrics"][k]) for k in agg["metrics"]), beats])
        p = agg["pid"].get(expt) or {}
        rows.append(["pid (reference)", "-", *(fmt_number(p.get(k)) if p else "not run" for k in agg["metrics"]), "-"])
        lines += markdown_table(["arm", "seeds", *(_label(k) for k in agg["metrics"]), "beats PID"], rows)
        bad = [f"{arm}: {n} {_label(k)}" for arm, a in agg["arms"].items()
               for k, n in (a["experiments"][expt].get("nonfinite") or {}).items() if n]
        if bad:
            lines += [f"Not finite (a diverged evaluation; left out of the statistics): {', '.join(bad)}.", ""]
    return lines


def _differences(agg: Mapping[str, Any], level: int, md_dir: Path | None = None) -> list[str]:
    b = agg["bootstrap"]
    lines = heading(level, "Arm differences") + [
        f"Median IAE of arm a minus arm b, {b['confidence']:.0%} bootstrap interval "
        f"({b['method']}, {b['n_resamples']} resamples, random_state {b['random_state']}; the "
        "arms resampled independently).", ""]
    if not agg["differences"]:
        return lines + ["*No pair of arms (" + ", ".join(f"{a} - {b}" for a, b in ARM_PAIRS) + ") was run.*", ""]
    return lines + markdown_table(
        ["experiment", "a - b", "median IAE a", "median IAE b", "difference", "95 % CI", "excludes 0"],
        [[d["experiment"], f"{d['a']} - {d['b']}", fmt_number(d["median_a"]), fmt_number(d["median_b"]),
          fmt_number(d["difference"]),
          f"[{fmt_number(d['ci_low'])}, {fmt_number(d['ci_high'])}]" if d["ci_low"] is not None
          else d.get("reason", "n/a"),
          fmt_number(d["excludes_zero"])] for d in agg["differences"]])


def _few_seed(agg: Mapping[str, Any], level: int, md_dir: Path | None = None) -> list[str]:
    r = agg.get("rliable")
    if not r:  # an aggregate.json from before the few-seed statistics
        return []
    conf = f"{round(100 * r['confidence'])} %"
    lines = heading(level, "Few-seed statistics (rliable)") + [
        "As Agarwal et al. (2021) recommend for 3-10 runs, computed by rliable: the interquartile "
        "mean (IQM, the mean of the middle half of the seeds: scipy's 25 % trimmed mean) with a "
        f"{conf} stratified bootstrap interval, and the probability that a seed of arm a does better "
        "(a lower cost) than a seed of arm b, ties counting half (0.5: the arms do not differ), "
        f"with a {conf} interval that resamples each arm on its own ({r['method']}, {r['reps']} "
        f"replications, numpy seed {r['random_state']}). The \"all\" rows pool the experiments, "
        "runs resampled within each: the IQM of each run's cost divided by the PID's on the same "
        "experiment (1: the PID's cost), and the probability averaged over the experiments.", ""]
    metrics = r["metrics"]
    rows = []
    for expt in [*agg["experiments"], ALL_EXPERIMENTS]:
        for arm, a in agg["arms"].items():
            cells = a["overall"] if expt == ALL_EXPERIMENTS else a["experiments"][expt]["iqm"]
            if not cells:
                continue
            n = {c["n_runs"] for c in cells.values()}
            name = "all (cost / PID's)" if expt == ALL_EXPERIMENTS else expt
            rows.append([name, arm, "/".join(map(str, sorted(n))),
                         *(ci_cell(cells[k]["iqm"], cells[k]["ci_low"], cells[k]["ci_high"]) if k in cells
                           else "n/a" for k in metrics)])
    lines += heading(level + 1, "Interquartile mean")
    lines += markdown_table(["experiment", "arm", "seeds", *(f"{_label(k)} IQM [{conf} CI]" for k in metrics)], rows)
    lines += heading(level + 1, "Probability of improvement")
    if not agg.get("improvement"):
        return lines + ["*No pair of arms (" + ", ".join(f"{a} - {b}" for a, b in ARM_PAIRS) + ") was run.*", ""]
    by_row: dict[tuple, dict[str, Mapping]] = {}
    for p in agg["improvement"]:
        by_row.setdefault((p["experiment"], p["a"], p["b"]), {})[p["metric"]] = p
    rows = [["all (mean over experiments)" if expt == ALL_EXPERIMENTS else expt, f"{a} vs {b}",
             *(ci_cell(ps[k]["probability"], ps[k]["ci_low"], ps[k]["ci_high"]) if k in ps else "n/a"
               for k in metrics)]
            for (expt, a, b), ps in by_row.items()]
    return lines + markdown_table(["experiment", "a vs b", *(f"P(a lower {_label(k)}) [{conf} CI]" for k in metrics)],
                                  rows)


def _missing(agg: Mapping[str, Any], level: int, md_dir: Path | None = None) -> list[str]:
    miss = agg.get("missing") or []
    if not miss:
        return []
    return heading(level, "Missing evaluations") + [
        f"{len(miss)} evaluations were not on disk, so the statistics above leave them out "
        "(`make reproduce-seeds` runs them):", ""] + [
        f"- `{m['name']}` on `{m['experiment']}` (`{m['path']}`)" for m in miss] + [""]


def _stability(agg: Mapping[str, Any], level: int, md_dir: Path | None = None) -> list[str]:
    lines = heading(level, "Stability across seeds")
    if not agg["stability"]:
        return lines + ["*No `stability/<arm>_s<seed>/stability.json` found.*", ""]
    lines += ["Median [min, max] over seeds; an infinite margin counts as \u221e.", ""]
    return lines + markdown_table(
        ["arm", "seeds", "plant fit (%)", "GM (dB)", "PM (deg)"],
        [[arm, str(s["n"]), range_cell(s["plant_fit_percent"]), range_cell(s["gm_db"]), range_cell(s["pm_deg"])]
         for arm, s in agg["stability"].items()])


def _front(agg: Mapping[str, Any], level: int, md_dir: Path | None = None) -> list[str]:
    front = agg.get("front")
    if not front:  # an aggregate.json from before the tracking-wear front
        return []
    lines = heading(level, "Distance to the tracking-wear front") + [
        "Each seed's evaluation placed against the front of `frontier/<experiment>/frontier.json` (the "
        "best IAE a PI of the frontier grid reaches at each valve travel; `make reproduce-seeds` runs it "
        "with every seed's policy overlaid, one marker per arm). Cells: median [25th, 75th percentile] "
        "over seeds of RL's IAE over the front's IAE at RL's valve travel (below 1: better than every "
        "PI at equal travel), and of RL's valve travel over the travel the front needs for RL's IAE "
        "(above 1: RL moves the valve further for the same tracking). \"beyond the front\": seeds with an "
        "IAE ratio below 1 (the Findings ask for 5 % more).", ""]
    rows, notes = [], []
    for expt, e in front["experiments"].items():
        if e["status"] is not None:
            notes.append(f"- `{expt}`: {e['status']}")
            continue
        if e["consistency"] != "checked":
            notes.append(f"- `{expt}`: compared {e['consistency']}")
        for arm, per in front["arms"].items():
            d = per.get(expt)
            if d is None:
                continue
            rows.append([expt, arm, iqr_cell(d["iae_ratio"]), iqr_cell(d["travel_ratio"]),
                         f"{d['beyond']['count']}/{d['beyond']['n']}"])
            notes += [f"- `{expt}`, `{x['name']}`: not placed ({x['reason']})" for x in d["not_placed"]]
    if rows:
        lines += markdown_table(["experiment", "arm", "IAE / front's IAE at equal travel",
                                 "travel / front's travel at equal IAE", "beyond the front"], rows)
    if notes:
        lines += ["Not placed:", "", *notes, ""]
    for expt, e in front["experiments"].items():
        if md_dir is not None and e.get("source"):
            lines += figure(Path(e["source"]).with_name("frontier.png"), f"{expt}: every seed against the front",
                            md_dir)
    return lines


#: The sections of the aggregate, in order; each ``(aggregate, heading level, md_dir) -> lines``
#: (``md_dir``: the folder of the Markdown file, for figure links; None: no figures).
SECTIONS: tuple[Callable[[Mapping[str, Any], int, Path | None], list[str]], ...] = (
    _intro, _experiment_tables, _differences, _few_seed, _front, _missing, _stability,
)


def render_sections(agg: Mapping[str, Any], level: int = 2, md_dir: Path | None = None) -> list[str]:
    """The aggregate's sections as Markdown lines, their headings at `level` (1 is ``#``); figure
    links relative to `md_dir` (None: no figures)."""
    return [line for section in SECTIONS for line in section(agg, level, md_dir)]


def render_markdown(agg: Mapping[str, Any], md_dir: Path | None = None) -> str:
    """``aggregate.md``: a title, then :func:`render_sections` at level 2."""
    return "\n".join(heading(1, TITLE) + render_sections(agg, 2, md_dir)).rstrip() + "\n"


def write_aggregate(agg: Mapping[str, Any], out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``aggregate.json`` and ``aggregate.md`` into `out_dir`; returns both paths."""
    out_dir = Path(out_dir)
    js, md = out_dir / "aggregate.json", out_dir / "aggregate.md"
    atomic_write_json(js, agg)
    atomic_write_text(md, render_markdown(agg, out_dir))
    return js, md


def write_seeds_aggregate(seeds_dir: str | Path, out_dir: str | Path | None = None, *,
                          experiments: list[str] | None = None) -> dict[str, Path]:
    """Read, summarise and write a seeds study's aggregate.

    Parameters
    ----------
    seeds_dir : str or Path
        The study, as ``make reproduce-seeds`` leaves it (``reporting.results`` has the layout).
    out_dir : str or Path, optional
        Default ``<seeds_dir>/aggregate``.
    experiments : list of str, optional
        The experiments to summarise; None: every one evaluated.

    Returns
    -------
    dict
        ``{"json": aggregate.json, "md": aggregate.md}``.
    """
    seeds_dir = Path(seeds_dir)
    results = load_seeds_study(seeds_dir, experiments)
    log.info("aggregating %d runs on %s", len(results["runs"]), ", ".join(results["experiments"]))
    js, md = write_aggregate(aggregate(results), Path(out_dir) if out_dir else seeds_dir / "aggregate")
    return {"json": js, "md": md}
