"""A study's aggregate rendered: ``aggregate.json``, ``aggregate.md`` and the front figures.

:func:`write_study_aggregate` reads a study from disk
(:func:`valve_torchrl.reporting.results.load_study`), summarises it
(:func:`valve_torchrl.analysis.study.study_aggregate`), and writes the summary as JSON, as
Markdown (:func:`render_markdown`, whose tables the README includes as generated) and one figure
per valve model (:func:`plot_study_fronts`, a pure function of the JSON): every seed of every arm
on the PI front of Expt-1, Expt-2 and Expt-5, one marker and colour per arm, log travel axis.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from valve_torchrl.analysis.study import (  # noqa: E402
    EXPERIMENTS,
    NO_TERMINATION,
    RANK_EXPERIMENTS,
    study_aggregate,
)
from valve_torchrl.formatting import fmt_number  # noqa: E402
from valve_torchrl.io import atomic_write_json, atomic_write_text  # noqa: E402
from valve_torchrl.reporting.results import load_study  # noqa: E402
from valve_torchrl.reporting.tables import figure, heading, iqr_cell, markdown_table, over_seeds  # noqa: E402

log = logging.getLogger(__name__)

__all__ = ["TITLE", "plot_study_fronts", "render_markdown", "render_sections", "verdict_cell",
           "write_study_aggregate"]

TITLE = "Study aggregate"
SHORT = {"expt1_constant": "Expt-1", "expt2_benchmark": "Expt-2", "expt5_arbitrary": "Expt-5"}
MARKERS = ("o", "s", "^", "v", "D", "P", "X", "*", "<", ">", "h", "p", "8", "d", "H")
COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan",
          "tab:orange", "tab:gray", "black")


def _short(expt: str) -> str:
    return SHORT.get(expt, expt)


def verdict_cell(v: Mapping[str, Any]) -> str:
    """``**met** (k/n seeds)`` / ``not met`` / ``not judged`` for a verdict of the analysis."""
    word = {True: "**met**", False: "not met", None: "not judged"}[v["met"]]
    return f"{word} ({v['seeds_all']}/{v['n']} seeds meet all)"


#: The tables' note on a median over fewer than the arm's seeds.
FEWER = "A cell marked (k/n): the median of the k of the arm's n seeds with a value (the others unplaced on the front, or diverged)."


def _parts_cell(v: Mapping[str, Any]) -> str:
    cells = []
    for p in v["parts"]:
        med = "n/a" if p["median"] is None else fmt_number(p["median"])
        if p["key"] == NO_TERMINATION and p["median"] is not None:  # its "median" is the count of seeds terminated
            med = f"{med} terminated"
        if p["median"] is not None and p.get("n_known", p["n"]) < p["n"]:  # the others fail the part
            med += f" (median of the {p['n_known']} with a value)"
        mark = {True: "\u2713", False: "\u2717", None: "?"}[p["met"]]
        cells.append(f"{p['key']} {med} {mark} {p['seeds_met']}/{p['n']}")
    return "; ".join(cells)


def _arm_cell(arm: str, a: Mapping[str, Any]) -> str:
    return f"`{arm}`"


def _intro(agg: Mapping[str, Any], level: int, md_dir: Path | None) -> list[str]:
    budgets = sorted({a["budget_scale"] for a in agg["arms"].values() if a["budget_scale"] is not None})
    n_runs = sum(a["n"] for a in agg["arms"].values())
    lines = [f"Study `{agg.get('study')}`: {len(agg['arms'])} arms, {n_runs} finished runs, "
             f"`curriculum.budget_scale` {', '.join(fmt_number(b) for b in budgets) or 'n/a'}. Each final "
             "policy evaluated on its own valve model (the author's valve is unclipped; such runs are also "
             "evaluated clipped), the evaluation's loop starting at rest as in the paper. Cells: median "
             "[25th, 75th percentile] over seeds. The front: the best IAE of a 32 x 32 PI grid at each valve "
             "travel on the same valve model (`frontier/<valve>/<experiment>/frontier.json`), read linearly "
             "in log10(travel); \"IAE / front\" is the run's IAE over the front's at the run's travel (below "
             "1: beyond the front), \"travel / front\" the run's travel over the travel the front needs for "
             "the run's IAE.", ""]
    notes = []
    for valve, by in agg["fronts"].items():
        for expt, f in by.items():
            if f["status"] is not None:
                notes.append(f"- front `{valve}`/`{expt}`: {f['status']}")
            elif f.get("consistency") != "checked":
                notes.append(f"- front `{valve}`/`{expt}`: compared {f['consistency']}")
    if notes:
        lines += ["Fronts not compared, or compared unchecked:", "", *notes, ""]
    return lines


def _summary(agg: Mapping[str, Any], level: int, md_dir: Path | None) -> list[str]:
    """One row per arm on its own valve, ranked: the screen table."""
    lines = heading(level, "Summary (each arm on its own valve, ranked)") + [
        "Medians over seeds. IAE / front: at the arm's own travel; goal and picture: the verdicts below, "
        "with the seeds that meet every part. " + FEWER, ""]
    rows = []
    for i, r in enumerate(agg["ranking"]):
        a = agg["arms"][r["arm"]]
        v = a["valves"][a["own_valve"]]
        e = v["experiments"]
        e1 = e[EXPERIMENTS[0]]["metrics"]

        def med(q, n=a["n"]):
            return over_seeds(fmt_number(q["median"]), q, n)

        rows.append([str(i + 1), _arm_cell(r["arm"], a), fmt_number(a["budget_scale"]), a["own_valve"], str(a["n"]),
                     *(x for expt in RANK_EXPERIMENTS for x in (med(e[expt]["front"]["iae_ratio"]),
                                                                med(e[expt]["metrics"]["valve_travel"]))),
                     med(e1["overshoot_pct"]), med(e1["settling_time_s"]), med(e1["tail_travel"]),
                     f"{v['terminations']['count']}/{v['terminations']['n']}",
                     verdict_cell(v["goal"]), verdict_cell(v["picture"]),
                     med(a.get("train_wall_s") or {"median": None, "n": 0})])
    return lines + markdown_table(
        ["rank", "arm", "budget", "valve", "seeds", *(f"{_short(x)} {h}" for x in RANK_EXPERIMENTS for h in ("IAE / front", "travel %")),
         "Expt-1 overshoot %", "Expt-1 settling s", "Expt-1 last-500 s travel %", "terminations",
         "issue 15 goal", "issue 14 Expt-1 picture", "training s (median)"], rows)


def _front_tables(agg: Mapping[str, Any], level: int, md_dir: Path | None) -> list[str]:
    lines = heading(level, "Tracking and wear against the front (Expt-2, Expt-5)")
    rank = {r["arm"]: i + 1 for i, r in enumerate(agg["ranking"])}
    for valve in agg["valves"]:
        rows = []
        for r in agg["ranking"]:
            a = agg["arms"][r["arm"]]
            v = a["valves"].get(valve)
            if v is None:
                continue
            cells = []
            for expt in RANK_EXPERIMENTS:
                e = v["experiments"][expt]
                fr = e["front"]
                cells += [over_seeds(iqr_cell(q), q, a["n"]) for q in (e["metrics"]["iae"], e["metrics"]["valve_travel"],
                                                                  fr["iae_ratio"])]
                cells.append(f"{fr['beyond']['count']}/{fr['beyond']['n']}")
            own = " (own)" if valve == a["own_valve"] else ""
            rows.append([str(rank[r["arm"]]) if valve == a["own_valve"] else "-", _arm_cell(r["arm"], a),
                         str(a["n"]), *cells, f"{valve}{own}"])
        if not rows:
            continue
        lines += heading(level + 1, f"Valve model `{valve}`")
        lines += markdown_table(
            ["rank", "arm", "seeds", *(f"{_short(e)} {h}" for e in RANK_EXPERIMENTS
                                       for h in ("IAE", "travel %", "IAE / front", "beyond")), "valve"], rows)
    lines += [f"Rank (own valve only): {agg['rules']['ranking']}. {FEWER}", ""]
    return lines


def _expt1_table(agg: Mapping[str, Any], level: int, md_dir: Path | None) -> list[str]:
    expt = EXPERIMENTS[0]
    lines = heading(level, "Expt-1: the step from 0 to 100") + [
        f"Settling: the 2 % band, \"settled\" the seeds that end inside it; at rest: the valve travel over "
        f"the last {fmt_number(agg['rules']['tail_s'])} s (from `trace.csv`); terminations: seeds whose "
        "evaluated flow leaves the training's stop range on any experiment (the evaluation itself cannot "
        "terminate: it runs the full 2000 s). " + FEWER, ""]
    rows = []
    for arm, a in agg["arms"].items():
        for valve, v in a["valves"].items():
            e = v["experiments"][expt]
            m = e["metrics"]
            t = v["terminations"]
            n = a["n"]
            rows.append([_arm_cell(arm, a), valve, str(n), *(over_seeds(iqr_cell(m[k]), m[k], n) for k in (
                "iae", "overshoot_pct", "settling_time_s")), f"{e['settled']['count']}/{e['settled']['n']}",
                *(over_seeds(iqr_cell(q), q, n) for q in (m["valve_travel"], m["tail_travel"], e["front"]["iae_ratio"])),
                f"{t['count']}/{t['n']}"])
    return lines + markdown_table(["arm", "valve", "seeds", "IAE", "overshoot %", "settling s", "settled",
                                   "travel %", "last-500 s travel %", "IAE / front", "terminations"], rows)


def _verdicts(agg: Mapping[str, Any], level: int, md_dir: Path | None) -> list[str]:
    lines = heading(level, "Verdicts") + [
        "Computed from the medians over seeds (`analysis/study.py`). **Issue 15's goal**: "
        + "; ".join(agg["rules"]["goal"]) + ". **Issue 14's Expt-1 picture** (the paper's RL): "
        + "; ".join(agg["rules"]["picture"]) + ". Parts: key, median, \u2713/\u2717, seeds that meet the "
        "part alone.", ""]
    rows = []
    for arm, a in agg["arms"].items():
        for valve, v in a["valves"].items():
            rows.append([_arm_cell(arm, a), valve + (" (own)" if valve == a["own_valve"] else ""), str(a["n"]),
                         verdict_cell(v["goal"]), _parts_cell(v["goal"]), verdict_cell(v["picture"]),
                         _parts_cell(v["picture"])])
    return lines + markdown_table(["arm", "valve", "seeds", "issue 15 goal", "goal parts", "issue 14 Expt-1 picture",
                                   "picture parts"], rows)


def _figures(agg: Mapping[str, Any], level: int, md_dir: Path | None) -> list[str]:
    if md_dir is None:
        return []
    lines = []
    for valve in agg["valves"]:
        png = md_dir / f"fronts_{valve}.png"
        lines += figure(png, f"every seed of every arm on the {valve} valve's PI front", md_dir)
    return lines


#: The aggregate's sections, in order; each ``(aggregate, heading level, md_dir) -> lines``.
SECTIONS = (_intro, _summary, _front_tables, _expt1_table, _verdicts, _figures)


def render_sections(agg: Mapping[str, Any], level: int = 2, md_dir: Path | None = None) -> list[str]:
    """The aggregate's sections as Markdown lines, headings at `level`; figures relative to `md_dir`."""
    return [line for s in SECTIONS for line in s(agg, level, md_dir)]


def render_markdown(agg: Mapping[str, Any], md_dir: Path | None = None) -> str:
    """``aggregate.md``: a title, then :func:`render_sections` at level 2."""
    return "\n".join(heading(1, TITLE) + render_sections(agg, 2, md_dir)).rstrip() + "\n"


def plot_study_fronts(agg: Mapping[str, Any], valve: str, out_png: str | Path,
                      experiments: Sequence[str] = EXPERIMENTS) -> Path | None:
    """Every seed of every arm evaluated on `valve`, on that valve's PI front, one panel per experiment.

    IAE against valve travel (both axes log): the front as a line (held past its largest travel,
    dotted), the paper's PID and Capaci as in the frontier run, each arm's seeds one marker and
    colour (a run with no valve travel cannot sit on the log axis and is left out of the panel).
    Returns the PNG written, or None when no arm was evaluated on `valve`.
    """
    arms = [(arm, a) for arm, a in agg["arms"].items() if valve in a["valves"]]
    if not arms:
        return None
    fig, axes = plt.subplots(1, len(experiments), figsize=(6.0 * len(experiments), 5.2), squeeze=False)
    for ax, expt in zip(axes[0], experiments, strict=True):
        f = (agg["fronts"].get(valve) or {}).get(expt) or {}
        front = f.get("front")
        travels = [p["valve_travel"] for _, a in arms for p in a["valves"][valve]["experiments"][expt]["points"]
                   if p["valve_travel"]]
        if front and front["valve_travel"]:
            w, c = front["valve_travel"], front["iae"]
            ax.plot(w, c, "-", color="0.3", lw=1.5, label="PI front (32 x 32 grid)")
            far = max([w[-1] * 1.5, *(t * 1.5 for t in travels)])
            if far > w[-1]:  # the front's IAE is held past its largest travel (the comparison's reading)
                ax.plot([w[-1], far], [c[-1], c[-1]], ":", color="0.3", lw=1.0)
            if expt in RANK_EXPERIMENTS:  # issue 15's goal: below 0.8 x the front, left of 500 % travel
                ax.plot(w, [0.8 * v for v in c], "--", color="tab:green", lw=0.8, label="0.8 x front (goal)")
                ax.axvline(500.0, color="tab:green", ls="--", lw=0.8)
        for name, style in (("pid", ("s", "tab:orange", "paper's PID")), ("capaci", ("D", "tab:green", "Capaci"))):
            m = (f.get("named") or {}).get(name)
            if m and m.get("iae") is not None and m.get("valve_travel"):
                ax.plot(m["valve_travel"], m["iae"], style[0], color=style[1], ms=9, mec="k", label=style[2])
        for i, (arm, a) in enumerate(arms):
            pts = [p for p in a["valves"][valve]["experiments"][expt]["points"]
                   if p["iae"] is not None and p["valve_travel"]]
            if pts:
                ax.plot([p["valve_travel"] for p in pts], [p["iae"] for p in pts], MARKERS[i % len(MARKERS)],
                        color=COLORS[i % len(COLORS)], ms=7, alpha=0.85, ls="none", label=f"{arm} ({a['n']} seeds)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("valve travel (%)")
        ax.set_ylabel("IAE")
        ax.set_title(f"{_short(expt)}, {valve} valve")
        ax.grid(True, which="both", alpha=0.3)
    legend: dict[str, Any] = {}
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            legend.setdefault(lab, h)
    labels, handles = list(legend), list(legend.values())
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=7, frameon=False)
    rows = math.ceil(len(labels) / 3)
    fig.tight_layout(rect=(0, min(0.45, 0.035 * rows + 0.02), 1, 1))
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def write_study_aggregate(study_dir: str | Path, out_dir: str | Path | None = None) -> dict[str, Path]:
    """Read, summarise and write a study's aggregate (``aggregate.json``, ``aggregate.md``, one
    ``fronts_<valve>.png`` per valve model) into `out_dir` (default ``<study_dir>/aggregate``).

    Returns
    -------
    dict
        ``{"json", "md", "figures": [png, ...]}``.
    """
    study_dir = Path(study_dir)
    study = load_study(study_dir)
    log.info("study %s: %d runs", study_dir, len(study["runs"]))
    agg = study_aggregate(study)
    out = Path(out_dir) if out_dir else study_dir / "aggregate"
    figs = [p for v in agg["valves"] if (p := plot_study_fronts(agg, v, out / f"fronts_{v}.png")) is not None]
    js, md = out / "aggregate.json", out / "aggregate.md"
    atomic_write_json(js, agg)
    atomic_write_text(md, render_markdown(agg, out))
    return {"json": js, "md": md, "figures": figs}
