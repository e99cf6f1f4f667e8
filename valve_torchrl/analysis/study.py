"""A study of many arms (issues 14 and 15): per arm, the seeds against the front and the goals.

A study (``make study-wear``, ``make study-reading``) trains every sweep of a list of sweep files
into ``<study>/train/<sweep>/<job>/``, evaluates each finished policy on Expt-1, Expt-2 and
Expt-5 under its own valve model (and, for an unclipped valve, also clipped), runs the PI front
once per valve model, and aggregates. :func:`valve_torchrl.reporting.results.load_study` reads
it from disk; :func:`study_aggregate` turns it into one dict (``aggregate.json``), which
``reporting.study`` renders as tables and figures. Nothing here reads or writes a file.

Readings (ours, **reading**):

- **Arm** = the job's overrides minus the seed (``reporting.results.job_arm``); two jobs are one
  arm when their resolved configs agree but for the seed.
- **Valve model** = ``(valve.clip, valve.boundary)`` of the run's training config:
  :data:`VALVES`. Each run is evaluated on its own (``own_valve``); a run trained on the
  author's unclipped valve is also evaluated on the clipped one (issue 14: "Report both"), which
  is the valve of the paper_text front and of every paper_text arm.
- **Median over seeds meets**: each part of a goal takes the median over the arm's seeds of its
  quantity and compares it with the threshold; ``seeds_met`` counts the seeds that meet the part
  on their own, ``seeds_all`` those that meet every part.
- **Settling** that never enters the 2 % band is the run's length (``plant.metrics``:
  ``settled`` false), which fails every settling threshold.
- **"At rest"** is the valve travel over the last :data:`TAIL_S` s of the Expt-1 run, counted
  by the one metrics module (``plant.metrics.WearCounter``) from the evaluation's ``trace.csv``.
- **Terminations**: the evaluation runs each experiment's full 2000 s and has no stop rule, so
  it cannot terminate. What *would* have ended a training episode is the flow leaving the run's
  training range: ``y > reward.max_flow`` or ``y < reward.min_flow`` (strictly: Expt-1 starts at
  ``y = 0``). A run whose evaluated flow leaves that range on any experiment counts as a
  termination; the goal's part holds when no seed has one.
- **Ranking** (the confirmation's rule, issue 15): arms ordered by the mean over Expt-2 and
  Expt-5 of their median IAE over the front's IAE at their own travel (on their own valve; lower
  first), then by the mean of their median valve travel; an arm without both ratios comes last.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from valve_torchrl.analysis.front_comparison import (
    FrontierRun,
    compare_with_front,
    consistency,
    front_missing,
)
from valve_torchrl.analysis.statistics import quartiles

__all__ = [
    "EXPERIMENTS",
    "GOAL",
    "PICTURE",
    "RANK_EXPERIMENTS",
    "TAIL_S",
    "VALVES",
    "Part",
    "study_aggregate",
    "trace_facts",
    "valve_name",
]

#: The study's experiments: the step response and the two tracking experiments.
EXPERIMENTS = ("expt1_constant", "expt2_benchmark", "expt5_arbitrary")
EXPT1, EXPT2, EXPT5 = EXPERIMENTS
#: The experiments whose distance to the front ranks the arms.
RANK_EXPERIMENTS = (EXPT2, EXPT5)
#: The window at the end of Expt-1 over which "at rest" is judged, s.
TAIL_S = 500.0
#: Valve models by name: ``(valve.clip, valve.boundary)`` (README "Two readings of the paper").
VALVES: dict[str, dict[str, Any]] = {"clipped": {"clip": True, "boundary": "stick"},
                                     "unclipped": {"clip": False, "boundary": "zero"}}
#: The valve of the paper_text reading and of the PI fronts of the seeds study.
CLIPPED = "clipped"
RL = "ddpg"


def valve_name(clip: bool, boundary: str) -> str:
    """The :data:`VALVES` name of a valve model; ValueError for one the study does not know."""
    for name, v in VALVES.items():
        if v["clip"] == bool(clip) and v["boundary"] == str(boundary):
            return name
    known = ", ".join(f"{n}: clip={v['clip']} boundary={v['boundary']}" for n, v in VALVES.items())
    raise ValueError(f"valve.clip={clip} valve.boundary={boundary}: not a valve model of a study ({known})")


def trace_facts(trace: Mapping[str, np.ndarray], *, tail_s: float = TAIL_S) -> dict[str, float]:
    """What the study reads from one controller's evaluation trace.

    Parameters
    ----------
    trace : mapping
        Columns of ``trace.csv`` for one controller (``reporting.results.read_trace``): ``t`` (s),
        ``y`` (flow), ``u`` and ``x`` (command and valve position, %), each ``(N,)``.
    tail_s : float
        The window at the end of the run, s.

    Returns
    -------
    dict
        ``tail_travel`` (valve travel over the samples with ``t > t_end - tail_s``, %, counted
        from the sample before the window by ``plant.metrics.WearCounter``), ``tail_s``,
        ``y_min`` and ``y_max`` (flow over the whole run).
    """
    import torch

    from valve_torchrl.plant.metrics import WearCounter

    t, x, u, y = (np.asarray(trace[k], dtype=float) for k in ("t", "x", "u", "y"))
    start = int(np.searchsorted(t, t[-1] - tail_s, side="right"))
    start = max(start, 1)
    counter = WearCounter(torch.tensor([x[start - 1]]), torch.tensor([u[start - 1]]))
    travel, _, _ = counter.update(torch.tensor(u[None, start:]), torch.tensor(x[None, start:]))
    return {"tail_travel": float(travel[0]), "tail_s": float(tail_s), "y_min": float(np.min(y)),
            "y_max": float(np.max(y))}


class Part:
    """One part of a goal: a quantity's median over seeds against a threshold."""

    def __init__(self, key: str, label: str, experiment: str, quantity: str, threshold: float):
        self.key, self.label, self.experiment, self.quantity, self.threshold = key, label, experiment, quantity, threshold

    def value(self, run_eval: Mapping[str, Mapping], front: Mapping[str, Mapping]) -> float | None:
        """The quantity of one run (None: not available), from its evaluation and front placement.

        A NaN (a trace quantity of a flow that diverged) is no value either: it fails the part as a
        seed without a value does, rather than turning the part's median into NaN."""
        if self.quantity in ("iae_ratio",):
            v = (front.get(self.experiment) or {}).get(self.quantity)
        else:
            v = (run_eval.get(self.experiment) or {}).get(self.quantity)
        return None if v is None or math.isnan(float(v)) else float(v)

    def seed_failed(self, front: Mapping[str, Mapping]) -> bool:
        """Whether a seed without a value lacks it by its own doing: the front cannot place it
        (its travel below the front's gentlest member); otherwise (no evaluation, no front) the
        data is missing and the part cannot be judged from that seed."""
        status = (front.get(self.experiment) or {}).get("status") or ""
        return self.quantity == "iae_ratio" and status.startswith("not comparable")


#: Issue 15's goal, each part ``value <= threshold`` (plus no termination).
GOAL = (
    Part("expt2_travel", "Expt-2 valve travel <= 500 %", EXPT2, "valve_travel", 500.0),
    Part("expt2_front", "Expt-2 IAE >= 20 % below the front at equal travel", EXPT2, "iae_ratio", 0.8),
    Part("expt5_travel", "Expt-5 valve travel <= 500 %", EXPT5, "valve_travel", 500.0),
    Part("expt5_front", "Expt-5 IAE >= 20 % below the front at equal travel", EXPT5, "iae_ratio", 0.8),
    Part("expt1_overshoot", "Expt-1 overshoot <= 5 %", EXPT1, "overshoot_pct", 5.0),
    Part("expt1_settling", "Expt-1 settling (2 %) <= 300 s", EXPT1, "settling_time_s", 300.0),
    Part("expt1_rest", "Expt-1 valve travel over the last 500 s <= 5 %", EXPT1, "tail_travel", 5.0),
)
#: Issue 14's "paper's Expt-1 picture": settling about 220 s, near ideally damped, smooth.
PICTURE = (
    Part("expt1_settling", "Expt-1 settling (2 %) <= 220 s", EXPT1, "settling_time_s", 220.0),
    Part("expt1_overshoot", "Expt-1 overshoot <= 5 %", EXPT1, "overshoot_pct", 5.0),
    Part("expt1_rest", "smooth: Expt-1 valve travel over the last 500 s <= 5 %", EXPT1, "tail_travel", 5.0),
)
NO_TERMINATION = "no_termination"


def _terminated(run: Mapping[str, Any], valve: str) -> bool | None:
    """Whether the run's evaluated flow left its training range on any experiment (None: unknown)."""
    lo, hi = run["stop_range"]
    seen = [e for e in (run["evals"].get(valve) or {}).values() if e.get("y_max") is not None]
    if not seen:
        return None
    # written as "not inside", so that a flow that diverged to NaN (y_min, y_max NaN) counts as having left
    return any(not (lo <= e["y_min"] and e["y_max"] <= hi) for e in seen)


def _verdict(parts: Sequence[Part], runs: Sequence[Mapping], valve: str, placed: Mapping[str, Mapping],
             with_termination: bool) -> dict[str, Any]:
    """Each part's median over seeds and seed count, and the verdict (None: a part not judged)."""
    out_parts, per_seed = [], {r["name"]: True for r in runs}
    for p in parts:
        vals = []
        for r in runs:
            v = p.value(r["evals"].get(valve) or {}, placed.get(r["name"]) or {})
            vals.append(v)
            per_seed[r["name"]] &= v is not None and v <= p.threshold
        known = [v for v in vals if v is not None]
        med = float(np.median(known)) if known else None
        # no seed with a value: not judged (None) when data is missing, failed when every seed's own
        # behaviour leaves it without one (no seed placed on a front that exists)
        none_placed = not known and bool(runs) and all(p.seed_failed(placed.get(r["name"]) or {}) for r in runs)
        # The median reported is the known values'; the verdict's median takes every seed, a seed
        # without a value failing the part, as it does in seeds_met: a seed whose valve travel is below
        # the front's gentlest member (a valve that hardly moves) has no front IAE at its travel, and
        # the arm must not pass on its other seeds alone (1 placed seed of 3 at 0.7 is no median <= 0.8)
        judged = _judged_median(known, len(vals) - len(known))
        out_parts.append({"key": p.key, "label": p.label, "threshold": p.threshold, "median": med,
                          "met": (False if none_placed else None) if judged is None else bool(judged <= p.threshold),
                          "seeds_met": sum(v is not None and v <= p.threshold for v in vals),
                          "n": len(vals), "n_known": len(known)})
    if with_termination:
        term = [_terminated(r, valve) for r in runs]
        for r, t in zip(runs, term, strict=True):
            per_seed[r["name"]] &= t is False
        n_term = sum(t is True for t in term)
        out_parts.append({"key": NO_TERMINATION, "label": "no termination in evaluation (flow within the "
                          "training's stop range on every experiment)", "threshold": 0.0,
                          "median": float(n_term), "met": None if any(t is None for t in term) else n_term == 0,
                          "seeds_met": sum(t is False for t in term), "n": len(term),
                          "n_known": sum(t is not None for t in term)})
    mets = [p["met"] for p in out_parts]
    met = False if any(m is False for m in mets) else (None if any(m is None for m in mets) else True)
    return {"met": met, "parts": out_parts, "seeds_all": sum(per_seed.values()), "n": len(runs)}


def _front_summary(fronts: Mapping[str, Mapping[str, FrontierRun]], pid: Mapping[str, Mapping[str, Mapping]],
                   experiments: Sequence[str]) -> dict[str, Any]:
    """Per valve and experiment: the front as points (for the figure) and its consistency."""
    out: dict[str, Any] = {}
    for valve, by_expt in fronts.items():
        for expt in experiments:
            fr = by_expt.get(expt)
            if fr is None:
                out.setdefault(valve, {})[expt] = {"status": front_missing(by_expt, expt), "source": None}
                continue
            ok, words = consistency(fr, (pid.get(valve) or {}).get(expt))
            out.setdefault(valve, {})[expt] = {
                "status": None if ok else words, "consistency": words, "source": fr.source,
                "family": fr.family, "mode": fr.mode, "n_members": fr.n_members,
                "front": {"valve_travel": fr.front.wear.tolist(), "iae": fr.front.cost.tolist()},
                "named": {k: {"iae": v.get("iae"), "valve_travel": v.get("valve_travel")}
                          for k, v in fr.named.items() if not k.startswith("policy_") and isinstance(v, Mapping)}}
    return out


def study_aggregate(study: Mapping[str, Any]) -> dict[str, Any]:
    """Per arm and valve model: medians over seeds, distances to the front and the two verdicts.

    Parameters
    ----------
    study : mapping
        :func:`valve_torchrl.reporting.results.load_study`'s dict: ``experiments``; ``runs``:
        ``[{"arm", "key", "seed", "name", "own_valve", "reading", "budget_scale", "curriculum",
        "stop_range": [min_flow, max_flow], "evals": {valve: {experiment: {metric: value, ...,
        "tail_travel", "y_min", "y_max"}}}}]``; ``pid``: ``{valve: {experiment: metrics}}``;
        ``fronts``: ``{valve: {experiment: FrontierRun}}``; optionally ``study`` (its folder).

    Returns
    -------
    dict
        ``arms``: ``{arm: {"seeds", "n", "own_valve", "reading", "budget_scale", "curriculum",
        "train_wall_s" (quartiles of the training time, s: training.json's stage_wall_s, every process's), "runs": [{"name", "seed"}], "valves": {valve: {"experiments": {experiment: {"metrics":
        {metric: quartiles}, "front": {"iae_ratio": quartiles, "travel_ratio": quartiles,
        "beyond": {"count", "n"}, "not_placed": [...]}, "points": [{"name", "seed", "iae",
        "valve_travel"}]}}, "terminations": {"count", "n", "names"}, "goal": verdict,
        "picture": verdict}}}}`` (a verdict: ``{"met", "parts": [{"key", "label", "threshold",
        "median", "met", "seeds_met", "n", "n_known"}], "seeds_all", "n"}``; ``met`` None when a
        part could not be judged); ``ranking``: ``[{"arm", "score", "travel"}]`` (the module's
        rule); ``fronts``: per valve and experiment the front's points, named controllers,
        source and consistency; ``pid``; ``experiments``; ``valves`` (:data:`VALVES`);
        ``rules`` (the thresholds in words).
    """
    experiments = list(study.get("experiments") or EXPERIMENTS)
    fronts = study.get("fronts") or {}
    pid = study.get("pid") or {}
    by_arm: dict[str, list[Mapping]] = {}
    for r in study.get("runs", []):
        by_arm.setdefault(r["arm"], []).append(r)
    arms: dict[str, Any] = {}
    for arm, runs in sorted(by_arm.items()):
        runs = sorted(runs, key=lambda r: r["seed"])
        own = runs[0]["own_valve"]
        valves: dict[str, Any] = {}
        for valve in dict.fromkeys([own, *(v for r in runs for v in r["evals"])]):
            exps, placed = {}, {r["name"]: {} for r in runs}
            for expt in experiments:
                rows = [(r["evals"].get(valve) or {}).get(expt) for r in runs]
                fr = (fronts.get(valve) or {}).get(expt)
                missing = front_missing(fronts.get(valve), expt)
                cs = []
                for r, m in zip(runs, rows, strict=True):
                    c = compare_with_front(m, fr, (pid.get(valve) or {}).get(expt), name=r["name"], missing=missing)
                    placed[r["name"]][expt] = c
                    cs.append((r, c))
                done = [c for _, c in cs if c["status"] is None]
                keys = ("iae", "valve_travel", "valve_reversals", *(
                    ("overshoot_pct", "settling_time_s", "tail_travel") if expt == EXPT1 else ()))
                exps[expt] = {
                    "metrics": {k: quartiles([(m or {}).get(k) for m in rows]) for k in keys},
                    "settled": {"count": sum(bool((m or {}).get("settled")) for m in rows), "n": len(rows)}
                    if expt == EXPT1 else None,
                    "front": {"iae_ratio": quartiles([c["iae_ratio"] for c in done]),
                              "travel_ratio": quartiles([c["travel_ratio"] for c in done]),
                              "beyond": {"count": sum(bool(c["beyond"]) for c in done), "n": len(done)},
                              "not_placed": [{"name": r["name"], "reason": c["status"]} for r, c in cs
                                             if c["status"] is not None]},
                    "points": [{"name": r["name"], "seed": r["seed"], "iae": (m or {}).get("iae"),
                                "valve_travel": (m or {}).get("valve_travel")} for r, m in zip(runs, rows, strict=True)],
                }
            term = [(r["name"], _terminated(r, valve)) for r in runs]
            valves[valve] = {
                "experiments": exps,
                "terminations": {"count": sum(t is True for _, t in term), "n": len(term),
                                 "names": [n for n, t in term if t]},
                "goal": _verdict(GOAL, runs, valve, placed, with_termination=True),
                "picture": _verdict(PICTURE, runs, valve, placed, with_termination=False),
            }
        first = runs[0]
        arms[arm] = {"seeds": [r["seed"] for r in runs], "n": len(runs), "own_valve": own,
                     "reading": first.get("reading"), "budget_scale": first.get("budget_scale"),
                     "curriculum": first.get("curriculum"), "key": first.get("key"),
                     "train_wall_s": quartiles([r.get("train_wall_s") for r in runs]),
                     "runs": [{"name": r["name"], "seed": r["seed"]} for r in runs], "valves": valves}
    used = [v for v in VALVES if any(v in a["valves"] for a in arms.values())]
    return {"study": study.get("study"), "experiments": experiments, "valves": {v: VALVES[v] for v in used},
            "arms": arms,
            "ranking": _ranking(arms), "fronts": _front_summary(fronts, pid, experiments), "pid": pid,
            "rules": {"goal": [p.label for p in GOAL] + ["no termination in evaluation"],
                      "picture": [p.label for p in PICTURE], "tail_s": TAIL_S,
                      "ranking": "mean over Expt-2 and Expt-5 of the median IAE / front's IAE at the arm's "
                                 "own travel, on its own valve, over every seed (a seed the front cannot place "
                                 "counts as failing, as in the verdicts; an arm whose median seed is unplaced "
                                 "is not ranked); lower first; ties by the mean median travel"}}


def _judged_median(known: Sequence[float], n_without: int) -> float | None:
    """The median over every seed, the ``n_without`` seeds without a value failing (+inf); None
    without a known value."""
    return float(np.median([*known, *[math.inf] * n_without])) if known else None


def _judged_ratio(front: Mapping[str, Any]) -> float | None:
    """The median IAE / front over every seed as the verdicts take it (:func:`_judged_median`, a
    seed the front cannot place failing, and so a placed seed whose ratio is NaN, a diverged
    IAE); None without a placed seed, or when the median seed is one without a value (the arm is
    not ranked)."""
    without = len(front["not_placed"]) + front["beyond"]["n"] - front["iae_ratio"]["n"]
    med = _judged_median(front["iae_ratio"]["values"], without)
    return med if med is not None and math.isfinite(med) else None


def _ranking(arms: Mapping[str, Any]) -> list[dict[str, Any]]:
    rows = []
    for arm, a in arms.items():
        exps = a["valves"][a["own_valve"]]["experiments"]
        ratios = [_judged_ratio(exps[e]["front"]) for e in RANK_EXPERIMENTS if e in exps]
        travels = [exps[e]["metrics"]["valve_travel"]["median"] for e in RANK_EXPERIMENTS if e in exps]
        ok = len(ratios) == len(RANK_EXPERIMENTS) and all(v is not None for v in ratios)
        rows.append({"arm": arm, "score": float(np.mean(ratios)) if ok else None,
                     "travel": float(np.mean(travels)) if travels and all(v is not None for v in travels) else None})
    return sorted(rows, key=lambda r: (r["score"] is None, r["score"] if r["score"] is not None else 0.0,
                                       r["travel"] if r["travel"] is not None else math.inf, r["arm"]))


# ---------------------------------------------------------------- findings rows
#: The readings of issue 14's study whose arms are "the author's MDP": every item of the author's
#: code (``author_code``, its schedule included) and every item but the schedule
#: (``author_code_rounds``). Any other ``author_*`` reading is one item alone on paper_text.
AUTHOR_READINGS = ("author_code", "author_code_rounds")


def _parts_words(v: Mapping[str, Any]) -> str:
    def med(p: Mapping[str, Any]) -> str:
        return "n/a" if p["median"] is None else f"{p['median']:.4g}"

    return ", ".join(f"{p['key']} {med(p)} ({p['seeds_met']}/{p['n']})" for p in v["parts"])


def _verdict_word(v: Mapping[str, Any]) -> str:
    if v["met"] is None:
        return "not run"
    return "reproduced" if v["met"] else ("mixed" if v["seeds_all"] else "not reproduced")


def _paper_text_words(reference: Mapping[str, Mapping] | None, expt: str, keys: Sequence[str]) -> str:
    m = ((reference or {}).get(expt) or {}).get(RL)
    if not m:
        return ""
    return "; paper_text (the report's DDPG): " + ", ".join(
        f"{k} {m[k]:.4g}" for k in keys if m.get(k) is not None)


def study_findings(studies: Mapping[str, Mapping[str, Any]],
                   reference: Mapping[str, Mapping] | None = None) -> list:
    """The Findings rows of the studies (issue 14's Expt-1 picture, issue 15's goal).

    Parameters
    ----------
    studies : mapping
        ``{study name: aggregate.json content}`` (:func:`study_aggregate`); a study absent gives
        no row.
    reference : mapping, optional
        The report's own evaluations (``{experiment: metrics.json}``): today's paper_text DDPG,
        quoted beside the studies' numbers.

    Returns
    -------
    list of Finding
        ``author_expt1_picture`` per arm of the author's MDP (``AUTHOR_READINGS``),
        with each single-item arm that meets the picture named; ``wear_goal`` for the study that
        ranks its arms by the front, its best arm's goal. Verdicts: ``reproduced`` when the median
        over seeds meets every part, ``mixed`` when some seed does, ``not reproduced`` otherwise.
    """
    from valve_torchrl.analysis.findings import Finding

    rows = []
    for name, agg in studies.items():
        arms = agg.get("arms") or {}
        author = {a: v for a, v in arms.items() if v.get("reading") in AUTHOR_READINGS}
        if author:
            ev = []
            for arm, a in author.items():  # on its own valve (the aggregate has the clipped one too)
                v = a["valves"][a["own_valve"]]
                ev.append(f"`{arm}` ({a['own_valve']}, {a['n']} seeds, budget {a['budget_scale']:g}): "
                          f"{_verdict_word(v['picture'])}, {v['picture']['seeds_all']}/{a['n']} seeds; "
                          f"{_parts_words(v['picture'])}")
            singles = [f"`{arm}` {a['valves'][a['own_valve']]['picture']['seeds_all']}/{a['n']}"
                       for arm, a in arms.items() if (a.get("reading") or "").startswith("author_")
                       and a.get("reading") not in AUTHOR_READINGS]
            if singles:
                ev.append("single items, seeds meeting the picture: " + ", ".join(singles))
            own = [a["valves"][a["own_valve"]]["picture"] for a in author.values()]
            verdict = ("reproduced" if any(p["met"] for p in own) else
                       "mixed" if any(p["seeds_all"] for p in own) else "not reproduced")
            rows.append(Finding(
                "author_expt1_picture",
                f"Issue 14 ({name}): the author's MDP gives the paper's Expt-1 picture",
                verdict, "; ".join(ev) + _paper_text_words(reference, EXPT1, ("settling_time_s", "overshoot_pct")),
                "median over seeds of settling (2 %) <= 220 s, overshoot <= 5 % and valve travel over the last "
                "500 s <= 5 % (smooth), on the run's own valve; reproduced when an author arm's median meets all, "
                "mixed when some seed does"))
        ranking = agg.get("ranking") or []
        if ranking and not author:
            best = ranking[0]["arm"]
            a = arms[best]
            v = a["valves"][a["own_valve"]]["goal"]
            met = [r["arm"] for r in ranking if arms[r["arm"]]["valves"][arms[r["arm"]]["own_valve"]]["goal"]["met"]]
            rows.append(Finding(
                "wear_goal", f"Issue 15 ({name}): an RL configuration beyond the PI front, smooth at rest",
                _verdict_word(v) if not met else "reproduced",
                f"best-ranked arm `{best}` ({a['n']} seeds, budget {a['budget_scale']:g}): {v['seeds_all']}/{a['n']} "
                f"seeds meet all; {_parts_words(v)}; arms whose median meets the goal: {', '.join(met) or 'none'}"
                + _paper_text_words(reference, EXPT2, ("iae", "valve_travel")),
                "issue 15's goal on the median over seeds: Expt-2 and Expt-5 travel <= 500 % and IAE <= 0.8 x the "
                "front's at that travel; Expt-1 overshoot <= 5 %, settling <= 300 s, last-500 s travel <= 5 %; no "
                "evaluation leaving the training's stop range"))
    return rows
