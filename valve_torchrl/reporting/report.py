"""The reproduction report: our numbers beside the paper's, the findings, and provenance.

:func:`build_report` reads a reproduce run directory (:func:`valve_torchrl.reporting.results.load_results`;
the layout is there) and writes ``report.md`` and ``report.html``, the same content; the HTML
(:mod:`valve_torchrl.reporting.html`) carries every figure inline (base64), so one file can be
opened or mailed alone. It runs nothing: every number comes from a result file, and a missing file
gives a ``not run`` row, never a crash.

The report is :data:`SECTIONS`, in order, each a function of the loaded results:

0. *Headline*: on Expt-1, Expt-2 and Expt-5, RL against the paper's PID and against the best PI
   at the same valve travel (the tracking-wear front of ``frontier/<experiment>/frontier.json``,
   :func:`valve_torchrl.analysis.front_comparison.headline`), with the frontier figures.
1. *Results beside the paper*: per experiment of :data:`valve_torchrl.paper.EXPERIMENTS`, the
   SPEC section 3 metrics of each controller (rows) with the paper's words above them; the
   Graded-Learning table (the paper's episodes and hours against our episodes and wall time); the
   stability table (the paper's plant fit, MSE, GM and PM against ours for the DDPG agent and the
   PID).
2. *Findings*: each claim of the paper judged by :mod:`valve_torchrl.analysis.findings`.
3. *Seeds aggregate*: the sections of ``aggregate.json`` (:mod:`valve_torchrl.reporting.aggregate`),
   if present.
3b. *Studies*: each study found beside the run (``<run>/../study-*/aggregate/aggregate.json``,
   :mod:`valve_torchrl.reporting.study`); their verdicts are also rows of the Findings.
4. *Provenance*: package versions, seed, the sha256 of the training config, wall times.

:func:`run_report` is the report app's work: a sweep's table, the seeds aggregate, then the
report. The report itself is a derived file: rebuilding it replaces ``report.md`` and
``report.html`` (the results it reads are never touched).
"""

from __future__ import annotations

import datetime as dt
import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from valve_torchrl.analysis.aggregate import PID, RL
from valve_torchrl.analysis.findings import Finding, evaluate_findings
from valve_torchrl.analysis.front_comparison import FRONT_IAE_RATIO_MAX, headline
from valve_torchrl.analysis.study import study_findings
from valve_torchrl.formatting import fmt_number
from valve_torchrl.io import atomic_write_text
from valve_torchrl.paper import (
    EXPERIMENTS,
    GRADES,
    STABILITY,
    TOTAL_EPISODES,
    TOTAL_HOURS,
    Experiment,
    experiment,
)
from valve_torchrl.reporting import aggregate as seeds_aggregate
from valve_torchrl.reporting import study as study_report
from valve_torchrl.reporting.html import markdown_to_html
from valve_torchrl.reporting.provenance import config_hash, package_versions
from valve_torchrl.reporting.results import Results, load_results, read_json, stale_results
from valve_torchrl.reporting.tables import figure, heading, markdown_table

log = logging.getLogger(__name__)

__all__ = [
    "CONTROLLERS",
    "METRIC_COLUMNS",
    "NOT_RUN",
    "SECTIONS",
    "Context",
    "build_report",
    "grades_rows",
    "headline_rows",
    "metrics_table",
    "render_markdown",
    "run_report",
    "stability_rows",
]

NOT_RUN = "not run"

#: SPEC section 3 metrics, in the column order of the tables (``plant.metrics.METRIC_KEYS``;
#: repeated here so building a report does not import torch -- a test checks they agree).
METRIC_COLUMNS = (
    "iae", "ise", "itae", "overshoot_pct", "settling_time_s", "rise_time_s", "ss_error",
    "valve_travel", "valve_reversals", "control_tv",
)
#: Controllers always listed (a missing one is a ``not run`` row); others found are added.
CONTROLLERS = (PID, RL, "capaci")


@dataclass(frozen=True)
class Context:
    """What every section reads: the loaded results, where the Markdown goes, the aggregate."""

    res: Results
    md_dir: Path
    aggregate: Mapping[str, Any] | None = None  # aggregate.json content
    aggregate_path: Path | None = None
    studies: Mapping[str, Mapping[str, Any]] | None = None  # {study dir: its aggregate.json content}


# ------------------------------------------------------------------------- headline
def _ratio_cell(v) -> str:
    return NOT_RUN if v is None else f"x{fmt_number(v)}"


def headline_rows(rows: Sequence[Mapping[str, Any]]) -> tuple[list[list[str]], list[list[str]]]:
    """The headline's two tables from :func:`~valve_torchrl.analysis.front_comparison.headline`.

    Returns
    -------
    (list, list)
        Rows against the paper's PID (experiment, RL IAE, RL travel, PID IAE, PID travel, RL/PID
        IAE, RL/PID travel) and against the front (experiment, front, front IAE at RL's travel,
        RL/front IAE, travel the front needs for RL's IAE, RL travel/that, beats, PID/front IAE at
        the PID's travel). A value that could not be computed is ``not run``.
    """
    vs_pid, vs_front = [], []
    for r in rows:
        title = experiment(r["experiment"]).title.split(":")[0]
        rl, pid, ratio = r["rl"] or {}, r["pid"] or {}, r["rl_over_pid"] or {}

        def num(d, k):
            return fmt_number(d[k]) if k in d else NOT_RUN

        vs_pid.append([title, num(rl, "iae"), num(rl, "valve_travel"), num(pid, "iae"), num(pid, "valve_travel"),
                       _ratio_cell(ratio.get("iae")), _ratio_cell(ratio.get("valve_travel"))])
        c, cp, fr = r["rl_front"], r["pid_front"], r["frontier"]
        front = NOT_RUN if fr is None else f"{fr['family']} {fr['mode']}, {fr['n_members']} members"
        if c["status"] is None:
            needs = "never" if c["front_travel"] is None else fmt_number(c["front_travel"])
            cells = [fmt_number(c["front_iae"]), _ratio_cell(c["iae_ratio"]), needs, _ratio_cell(c["travel_ratio"]),
                     f"**{fmt_number(c['beats'])}**"]
        else:
            cells = [NOT_RUN] * 5
        vs_front.append([title, front, *cells, _ratio_cell(cp["iae_ratio"])])
    return vs_pid, vs_front


def _headline_section(ctx: Context) -> list[str]:
    rows = headline(ctx.res.experiments, ctx.res.fronts)
    beats_pid = [r["rl_over_pid"]["iae"] < 1.0 for r in rows if r["rl_over_pid"]]
    judged = [r["rl_front"]["beats"] for r in rows if r["rl_front"]["status"] is None]
    lines = heading(2, "Headline: RL against the paper's PID and the best PI at equal valve travel") + [
        f"RL's IAE is below the paper's PID's on {sum(beats_pid)} of {len(beats_pid)} experiments with both; "
        f"RL beats the best PI at its own valve travel (an IAE at most {FRONT_IAE_RATIO_MAX:g} x the front's "
        f"there) on {sum(judged)} of {len(judged)} experiments with a front.", "",
        "The numbers of RL (`ddpg`) and the PID are the evaluation's (`eval/<experiment>/metrics.json`). "
        "The best PI at a valve travel is the tracking-wear front of `frontier/<experiment>/frontier.json` "
        "(`python -m valve_torchrl.frontier`: a grid of PI controllers in one batched run, the same noise) "
        "read at that travel, linear in log10(travel) between front members (an interpolation: no member "
        "reaches the line there; past the largest member it is that member's own IAE). Valve travel in % "
        "(the sum of |dx|); ratios are RL's over the other's.", ""]
    stale = stale_results(ctx.res.root)
    if stale:  # a retrained policy: these numbers are the earlier policy's
        lines += [f"**Stale:** older than `train/policy.pt`, so from an earlier policy: "
                  f"{', '.join(f'`{p}`' for p in stale)}. Rerun the evaluation and the fronts (move them away, "
                  "then `make reproduce`).", ""]
    vs_pid, vs_front = headline_rows(rows)
    lines += heading(3, "RL against the paper's PID")
    lines += markdown_table(["experiment", "RL IAE", "RL valve travel", "PID IAE", "PID valve travel",
                             "RL / PID IAE", "RL / PID valve travel"], vs_pid)
    lines += heading(3, "RL against the best PI at equal valve travel")
    lines += markdown_table(["experiment", "front", "best PI's IAE at RL's travel", "RL / best PI IAE",
                             "travel the front needs for RL's IAE", "RL travel / that",
                             f"RL beats the best PI (<= x{FRONT_IAE_RATIO_MAX:g})",
                             "PID / best PI IAE at the PID's travel"], vs_front)
    def why(r):  # "RL not evaluated" where the evaluation's file is there but cannot be read: say so
        rel = f"eval/{r['experiment']}/metrics.json"
        absent = ctx.res.experiments.get(r["experiment"]) is None and (ctx.res.root / rel).is_file()
        return f"{r['rl_front']['status']} (`{rel}` {_absent(ctx.res.root, rel)})" if absent else r["rl_front"]["status"]

    notes = [f"- {r['experiment']}: {why(r)}" for r in rows if r["rl_front"]["status"] is not None]
    notes += [f"- {r['experiment']}: the frontier run's PID was not compared ({r['rl_front']['consistency']})"
              for r in rows if (r["rl_front"]["consistency"] or "").startswith("unchecked")]
    if notes:
        lines += ["Not compared, or compared unchecked:", "", *notes, ""]
    for r in rows:
        lines += figure(ctx.res.root / "frontier" / r["experiment"] / "frontier.png",
                        f"{r['experiment']}: tracking against valve wear", ctx.md_dir)
    return lines


# ---------------------------------------------------------------------- experiments
def _controllers(*metric_dicts: Mapping | None) -> list[str]:
    found = [c for m in metric_dicts if m for c in m if c not in CONTROLLERS]
    return [*CONTROLLERS, *dict.fromkeys(found)]


def metrics_table(metrics: Mapping | None, controllers: Sequence[str] | None = None) -> list[str]:
    """The metrics of one case: rows = controllers, columns = :data:`METRIC_COLUMNS`.

    A controller absent from `metrics` (or `metrics` None) is a row of ``not run``; a metric that
    does not apply (null) is ``n/a``.
    """
    controllers = list(controllers or _controllers(metrics))
    rows = []
    for ctrl in controllers:
        m = (metrics or {}).get(ctrl)
        rows.append([ctrl, *([fmt_number(m.get(k)) for k in METRIC_COLUMNS] if isinstance(m, Mapping)
                             else [NOT_RUN] * len(METRIC_COLUMNS))])
    return markdown_table(["controller", *METRIC_COLUMNS], rows)


def _absent(root: Path, rel: str) -> str:
    """Why a result file gave no content: ``is missing``, or ``is present but unreadable`` (a truncated
    or malformed file; ``io.read_json`` logs its error)."""
    return "is present but unreadable (the log names the error)" if (root / rel).is_file() else "is missing"


def _experiment_section(res: Results, e: Experiment, md_dir: Path) -> list[str]:
    m = res.experiments.get(e.name)
    d = res.root / "eval" / e.name
    lines = heading(4, f"{e.title} (`{e.name}`)") + [f"*Paper:* {e.paper}", ""]
    if m is None:
        lines += [f"*{NOT_RUN}: `eval/{e.name}/metrics.json` {_absent(res.root, f'eval/{e.name}/metrics.json')}.*", ""]
    if not e.cases:
        lines += metrics_table(m)
        return lines + figure(d / f"{e.name}.png", e.name, md_dir)
    cases = [*e.cases, *(c for c in (m or {}) if c not in e.cases)]
    ctrls = _controllers(*((m or {}).get(c) for c in cases))
    for case in cases:
        lines += heading(5, f"Case `{case}`")
        lines += metrics_table((m or {}).get(case), ctrls)
        lines += figure(d / case / f"{case}.png", f"{e.name} {case}", md_dir)
    return lines + figure(d / f"{e.name}_grid.png", f"{e.name} grid", md_dir)


# -------------------------------------------------------------------------- training
def grades_rows(training: Mapping | None) -> list[list[str]]:
    """Rows of the Graded-Learning table: the paper's grades, then the total.

    Columns: grade, paper episodes, paper time (h), our episodes, our wall time (s), our wall
    time (min), speed-up (paper time / ours), speed-up per episode (the same per episode, fair
    when our budget is scaled). Our numbers are the stages of that grade in ``training.json``.
    """
    stages = list((training or {}).get("stages") or [])

    def ours(mine: list, p_eps: int | None, p_h: float | None) -> list[str]:
        """Our cells of the stages ``mine``: a speed-up needs the paper's numbers (``-`` for a
        grade the paper lacks) and every stage's own clock (``n/a`` where one is missing)."""
        eps = sum(int(s.get("episodes") or 0) for s in mine)
        if not eps:
            return [NOT_RUN] * 5
        walls = [s.get("wall_s") for s in mine]
        if any(w is None or not float(w) > 0 for w in walls):
            return [str(eps), "n/a", "n/a", "n/a", "n/a"]
        wall = sum(float(w) for w in walls)
        if p_eps is None:
            return [str(eps), fmt_number(wall), fmt_number(wall / 60.0), "-", "-"]
        speed = p_h * 3600.0 / wall
        per_episode = (p_h * 3600.0 / p_eps) / (wall / eps)
        return [str(eps), fmt_number(wall), fmt_number(wall / 60.0), fmt_number(speed),
                fmt_number(per_episode)]

    rows = []
    for grade, label, p_eps, p_h in GRADES:
        rows.append([label, str(p_eps), fmt_number(p_h), *ours([s for s in stages if s.get("grade") == grade],
                                                               p_eps, p_h)])
    known = {g.option for g in GRADES}
    others = [s for s in stages if s.get("grade") not in known]
    for s in others:  # a grade the paper's table does not have (e.g. ``nominal``)
        rows.append([str(s.get("grade")), "-", "-", *ours([s], None, None)])
    # The total compares like with like: the paper's grades only
    label = "Total (the paper's grades)" if others else "Total"
    rows.append([label, str(TOTAL_EPISODES), fmt_number(TOTAL_HOURS),
                 *ours([s for s in stages if s.get("grade") in known], TOTAL_EPISODES, TOTAL_HOURS)])
    return rows


def _training_section(res: Results, md_dir: Path) -> list[str]:
    t = res.training
    lines = heading(3, "Graded Learning: episodes and training time")
    if t is None:
        lines += [f"*{NOT_RUN}: `train/training.json` {_absent(res.root, 'train/training.json')}.*", ""]
    else:
        lines += [f"Curriculum `{t.get('curriculum')}`, seed {t.get('seed')}; the whole run took "
                  f"{fmt_number(t.get('wall_s'))} s, the stages {fmt_number(t.get('stage_wall_s'))} s.", ""]
    lines += markdown_table(["grade", "paper episodes", "paper time (h)", "our episodes", "our wall time (s)",
                             "our wall time (min)", "speed-up (x)", "speed-up per episode (x)"], grades_rows(t))
    return lines + figure(res.root / "train" / "learning_curves.png", "learning curves", md_dir)


# ------------------------------------------------------------------------- stability
def _margin(doc: Mapping, key: str) -> str:
    """GM (dB) or PM (deg) of a stability document; an infinite margin (null) is ``∞``."""
    if doc.get(f"{key.split('_')[0]}_infinite"):
        return "\u221e"
    return fmt_number(doc.get(key))


def stability_rows(stab: Mapping[str, Mapping | None]) -> list[list[str]]:
    """Rows of the stability table: quantity, the paper, ddpg, pid (``not run`` if absent)."""

    def col(ctrl: str, get) -> str:
        doc = stab.get(ctrl)
        if doc is None:
            return NOT_RUN
        try:
            return get(doc)
        except (KeyError, TypeError):
            return "n/a"

    def analytic(doc, key):
        a = doc.get("analytic_C")
        return _margin(a, key) if a else "n/a"

    quantities = [
        ("plant fit P (%)", STABILITY["plant_fit_percent"], lambda d: fmt_number(d["P"]["fit_percent"])),
        ("plant MSE", STABILITY["plant_mse"], lambda d: fmt_number(d["P"]["mse"])),
        ("controller fit C (%)", None, lambda d: fmt_number(d["C"]["fit_percent"])),
        ("gain margin (dB)", STABILITY["gm_db"], lambda d: _margin(d, "gm_db")),
        ("phase margin (deg)", STABILITY["pm_deg"], lambda d: _margin(d, "pm_deg")),
        ("closed loop stable", None, lambda d: fmt_number(bool(d["closed_loop"]["stable"]))),
        ("GM with the analytic C(s) (dB)", None, lambda d: analytic(d, "gm_db")),
        ("PM with the analytic C(s) (deg)", None, lambda d: analytic(d, "pm_deg")),
    ]
    return [[name, fmt_number(paper), col(RL, get), col(PID, get)] for name, paper, get in quantities]


def _stability_section(res: Results, md_dir: Path) -> list[str]:
    p = STABILITY
    lines = heading(3, "Stability") + [
        f"*Paper:* plant fit {p['plant_fit_percent']} % (MSE {p['plant_mse']}); GM {p['gm_db']} dB, PM "
        f"{p['pm_deg']} deg for the RL loop. Ours: `C` and `P` estimated from closed-loop data (SPEC "
        "section 4); an infinite margin (no crossover) is shown as \u221e.", ""]
    for c in (c for c, d in res.stability.items() if d is None):
        rel = f"stability/{c}/stability.json"
        lines += [f"*{NOT_RUN}: `{rel}` {_absent(res.root, rel)}.*", ""]
    lines += markdown_table(["quantity", "paper", RL, PID], stability_rows(res.stability))
    for ctrl in (RL, PID):
        for fig in ("stability_bode", "stability_step"):
            lines += figure(res.root / "stability" / ctrl / f"{fig}.png", f"{ctrl} {fig}", md_dir)
    return lines


def _results_section(ctx: Context) -> list[str]:
    lines = heading(2, "Results beside the paper") + heading(3, "Experiments") + [
        "Metrics of SPEC section 3 over the whole run (`e = r - y` against the clean "
        "reference): `iae`, `ise`, `itae` (flow s, flow^2 s, flow s^2), step response "
        "(`overshoot_pct`, `settling_time_s`, `rise_time_s`; single-step runs only, else n/a), "
        "`ss_error` (mean |e| over the last 10 %), valve wear (`valve_travel`, "
        "`valve_reversals`, `control_tv`, % of travel).", ""]
    for e in EXPERIMENTS:
        lines += _experiment_section(ctx.res, e, ctx.md_dir)
    return lines + _training_section(ctx.res, ctx.md_dir) + _stability_section(ctx.res, ctx.md_dir)


# -------------------------------------------------------------------------- findings
def _findings_table(findings: Sequence[Finding]) -> list[str]:
    counts = {v: sum(f.verdict == v for f in findings) for v in dict.fromkeys(f.verdict for f in findings)}
    lines = heading(2, "Findings") + [
        "Each claim of the paper is a rule over our numbers "
        "(`valve_torchrl.analysis.findings`); \u2713/\u2717 mark each check. "
        + ", ".join(f"{n} {v}" for v, n in counts.items()) + ".", ""]
    lines += markdown_table(["claim", "our numbers", "verdict"],
                            [[f.claim, f.evidence, f"**{f.verdict}**"] for f in findings])
    lines += ["Rules:", ""] + [f"- `{f.key}`: {f.rule}" for f in findings] + [""]
    return lines


def _findings_section(ctx: Context) -> list[str]:
    findings = evaluate_findings(ctx.res.experiments, ctx.res.traces, ctx.res.fronts)
    return _findings_table(findings + study_findings(ctx.studies or {}, ctx.res.experiments))


# --------------------------------------------------------------------------- studies
def _studies_section(ctx: Context) -> list[str]:
    if not ctx.studies:
        return []
    lines = heading(2, "Studies")
    for name, agg in ctx.studies.items():
        lines += heading(3, f"`{name}`") + study_report.render_sections(agg, 4, None)
    return lines


def _find_studies(root: Path) -> dict[str, Mapping[str, Any]]:
    """The studies beside the run (``<root>/../study-*/aggregate/aggregate.json``), by folder name."""
    out = {}
    for path in sorted(root.parent.glob("study-*/aggregate/aggregate.json")):
        doc = read_json(path)
        if doc is not None:
            out[path.parent.parent.name] = doc
    return out


# --------------------------------------------------------------------------- aggregate
def _aggregate_section(ctx: Context) -> list[str]:
    lines = heading(2, seeds_aggregate.TITLE)
    if ctx.aggregate is None:
        return lines + [f"*{NOT_RUN}: no seeds aggregate (`aggregate/aggregate.json`; "
                        "`python -m valve_torchrl.report seeds_dir=...` builds it).*", ""]
    return lines + [f"From `{ctx.aggregate_path}`.", ""] + seeds_aggregate.render_sections(ctx.aggregate, 3,
                                                                                            ctx.md_dir)


def _find_aggregate(root: Path) -> Path | None:
    """``<root>/aggregate/aggregate.json``, else the default seeds study's ``<root>-seeds/...``."""
    for cand in (root / "aggregate" / "aggregate.json",
                 root.parent / f"{root.name}-seeds" / "aggregate" / "aggregate.json"):
        if cand.is_file():
            return cand
    return None


# ------------------------------------------------------------------------ provenance
def _provenance_section(ctx: Context) -> list[str]:
    prov, t = ctx.res.provenance, ctx.res.training
    recorded = bool(prov and prov.get("versions"))
    versions = prov["versions"] if recorded else package_versions()
    source = ("recorded by the pipeline (`provenance.json`)" if recorded
              else "of the environment that built this report (no `provenance.json`)")
    if prov and prov.get("wall_s") is not None:
        wall = f"{fmt_number(prov['wall_s'])} s ({fmt_number(prov['wall_s'] / 60)} min), `provenance.json`"
    elif t and t.get("wall_s") is not None:
        wall = f"{fmt_number(t['wall_s'])} s ({fmt_number(t['wall_s'] / 60)} min), training only (`training.json`)"
    else:
        wall = NOT_RUN
    cfg = ctx.res.root / "train" / ".hydra" / "config.yaml"
    rows = [[k, v if v is not None else "not installed"] for k, v in versions.items()]
    rows += [
        ["seed", t.get("seed") if t else NOT_RUN],
        ["curriculum", t.get("curriculum") if t else NOT_RUN],
        ["config hash (sha256 of `train/.hydra/config.yaml`)", config_hash(cfg) or NOT_RUN],
        ["total wall time", wall],
    ]
    if prov:
        rows += [["started", prov.get("started")], ["finished", prov.get("finished")],
                 ["git commit", prov.get("git_commit") or "unknown"]]
    lines = heading(2, "Provenance") + [f"Versions {source}.", ""] + markdown_table(["item", "value"], rows)
    if prov and prov.get("steps"):
        lines += markdown_table(["step", "wall time (s)"], [[k, fmt_number(v)] for k, v in prov["steps"].items()])
    return lines


# ----------------------------------------------------------------------------- build
#: The report's sections, in order; each ``(Context) -> Markdown lines``. A new section is one
#: function and one entry here.
SECTIONS: tuple[Callable[[Context], list[str]], ...] = (
    _headline_section, _results_section, _findings_section, _aggregate_section, _studies_section,
    _provenance_section,
)


def render_markdown(ctx: Context) -> str:
    """The report's Markdown for loaded results; figure links are relative to ``ctx.md_dir``."""
    now = dt.datetime.now(dt.UTC).replace(microsecond=0).isoformat()
    lines = heading(1, "Reproduction report: Reinforcement Learning for Control of Valves") + [
        f"Run directory `{ctx.res.root}`; built {now}. Paper: Siraskar, \"Reinforcement Learning "
        "for Control of Valves\". Every number below is read from the run's result files; "
        f"a missing input reads *{NOT_RUN}*.", ""]
    for section in SECTIONS:
        lines += section(ctx)
    return "\n".join(lines).rstrip() + "\n"


def build_report(reproduce_dir: str | Path, out_md: str | Path | None = None,
                 out_html: str | Path | None = None, *, aggregate_json: str | Path | None = None) -> Path:
    """Write ``report.md`` and ``report.html`` for a reproduce run directory.

    Parameters
    ----------
    reproduce_dir : str or Path
        The run directory (layout in :mod:`valve_torchrl.reporting.results`). Missing parts give
        ``not run`` rows.
    out_md, out_html : str or Path, optional
        Where to write; default ``<reproduce_dir>/report.md``, and ``report.html`` beside the
        markdown. Figure links in the markdown are relative to its folder.
    aggregate_json : str or Path, optional
        A seeds aggregate to embed; default ``<reproduce_dir>/aggregate/aggregate.json``, else
        ``<reproduce_dir>-seeds/aggregate/aggregate.json`` (the default seeds study), if present.

    Returns
    -------
    Path
        The markdown file written.
    """
    root = Path(reproduce_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"reproduce_dir: no directory {root}")
    out_md = Path(out_md) if out_md else root / "report.md"
    out_html = Path(out_html) if out_html else out_md.with_suffix(".html")
    agg_path = Path(aggregate_json) if aggregate_json else _find_aggregate(root)
    agg = read_json(agg_path) if agg_path else None
    ctx = Context(res=load_results(root), md_dir=out_md.parent, aggregate=agg,
                  aggregate_path=agg_path if agg is not None else None, studies=_find_studies(root))
    md = render_markdown(ctx)
    atomic_write_text(out_md, md)
    atomic_write_text(out_html, markdown_to_html(md, out_md.parent, title=f"Reproduction report: {root}"))
    log.info("report written to %s and %s", out_md, out_html)
    return out_md


def run_report(reproduce_dir: str | Path | None, seeds_dir: str | Path | None = None, *,
               out_md: str | Path | None = None, out_html: str | Path | None = None,
               experiments: Sequence[str] | None = None, sweep_dir: str | Path | None = None,
               study_dir: str | Path | None = None) -> dict[str, Any]:
    """The report app's work: a sweep's aggregate (if `sweep_dir`), a study's (if `study_dir`),
    the seeds aggregate (if `seeds_dir`, from the evaluations on disk), then the report (if
    `reproduce_dir`).

    Returns
    -------
    dict
        ``{"sweep": path of sweep.md or None, "study": path of the study's aggregate.md or None,
        "aggregate": path of aggregate.md or None, "report": path of report.md or None}``.
    """
    if reproduce_dir is None and seeds_dir is None and sweep_dir is None and study_dir is None:
        raise ValueError("reproduce_dir, seeds_dir, sweep_dir and study_dir are all null: set at least one")
    sweep_md = None
    if sweep_dir is not None:
        from valve_torchrl.reporting.sweep import run_sweep_aggregation

        sweep_md = run_sweep_aggregation(sweep_dir)["md"]
    study_md = None
    if study_dir is not None:
        from valve_torchrl.reporting.study import write_study_aggregate

        study_md = write_study_aggregate(study_dir)["md"]
    agg = None
    if seeds_dir is not None:
        agg = seeds_aggregate.write_seeds_aggregate(seeds_dir, experiments=list(experiments) if experiments else None)
    report = None
    if reproduce_dir is not None:
        root = Path(reproduce_dir)
        if not any((root / d).is_dir() for d in ("train", "eval", "stability")):
            # Hydra has made the log folder by now, so test the results, not the folder.
            raise FileNotFoundError(f"reproduce_dir: {root} holds no train/, eval/ or stability/ "
                                    "results; run the reproduce pipeline first (or reproduce_dir=null)")
        report = build_report(reproduce_dir, out_md, out_html, aggregate_json=agg["json"] if agg else None)
    return {"sweep": sweep_md, "study": study_md, "aggregate": agg["md"] if agg else None, "report": report}
