"""Seeds aggregate: the final policies of a seeds study, beside the PID, summarised per arm.

The paper trained one agent; one seed says little about a training recipe. A seeds study (a
Hydra multirun over ``curriculum=graded,direct`` and ``seed=...``, then an evaluate multirun of
each final policy and of the PID, ``make reproduce-seeds``) leaves one evaluation per (arm, seed)
and experiment on disk; :func:`valve_torchrl.reporting.results.load_seeds_study` reads them.
:func:`aggregate` turns those loaded results into one dict (``aggregate.json``):

- per arm and experiment, the median and interquartile range over seeds of IAE, settling time,
  overshoot and valve travel, and how many seeds beat the PID on IAE;
- a bootstrap confidence interval of the difference of the arms' median IAE (graded - direct);
- the few-seed statistics of Agarwal et al. (2021), by rliable: the interquartile mean (IQM) of
  IAE and valve travel per arm with a stratified bootstrap interval, per experiment and over all
  experiments at once (each run's cost divided by the PID's on the same experiment, so that the
  experiments share one scale), and the probability that a seed of one arm does better than a
  seed of the other (lower cost), per experiment and averaged over experiments;
- where the stability analyses of the seeds exist, the median and range of plant fit, GM and PM.

Statistics (ours, **reading**): see :mod:`valve_torchrl.analysis.statistics`. The two arms are
independent samples (seed ``s`` of one arm has nothing to do with seed ``s`` of the other); a run
enters the all-experiments statistics only when it has every experiment.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from valve_torchrl.analysis.front_comparison import seeds_front_distances
from valve_torchrl.analysis.statistics import (
    BOOTSTRAP_METHOD,
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    CONFIDENCE,
    RLIABLE_METHOD,
    RLIABLE_RESAMPLES,
    bootstrap_median_difference,
    improvement_probability,
    iqm_interval,
    quartiles,
    value_range,
)

__all__ = [
    "AGG_METRICS",
    "ALL_EXPERIMENTS",
    "ARM_PAIRS",
    "FEW_SEED_METRICS",
    "PID",
    "RL",
    "STABILITY_KEYS",
    "aggregate",
]

#: Metrics summarised per arm and experiment (step-response ones are n/a off Expt-1).
AGG_METRICS = ("iae", "settling_time_s", "overshoot_pct", "valve_travel")
#: Metrics of the rliable statistics: costs, lower is better, defined for every experiment.
FEW_SEED_METRICS = ("iae", "valve_travel")
#: Arm differences reported: (a, b) gives a CI of median_a - median_b of the IAE and P(a better than b).
ARM_PAIRS = (("graded", "direct"),)
#: The ``experiment`` of the statistics over all experiments at once.
ALL_EXPERIMENTS = "all"
#: Quantities of ``stability.json`` summarised over seeds.
STABILITY_KEYS = ("plant_fit_percent", "gm_db", "pm_deg")
PID = "pid"
RL = "ddpg"


def _value(run: Mapping, experiment: str, metric: str) -> float | None:
    """The run's value; NaN where an evaluation that ran has none of a metric that every run has
    (:data:`FEW_SEED_METRICS`): the JSON writer stores a diverged NaN or inf as null (``io``), so
    that null is a diverged evaluation, counted by ``_nonfinite``, not a metric that does not apply."""
    evaluation = run["metrics"].get(experiment)
    if evaluation is None:
        return None  # not evaluated (results["missing"])
    v = evaluation.get(metric)
    return math.nan if v is None and metric in FEW_SEED_METRICS else v


def _finite(v) -> bool:
    return v is not None and math.isfinite(v)


def _values(runs: Sequence[Mapping], experiment: str, metric: str) -> list[float]:
    """The runs' finite values of ``metric``: a diverged evaluation's NaN or inf is no score for
    the few-seed statistics (``_nonfinite`` counts them for the table)."""
    return [v for r in runs if _finite(v := _value(r, experiment, metric))]


def _nonfinite(runs: Sequence[Mapping], experiment: str, metric: str) -> int:
    return sum(v is not None and not _finite(v) for v in (_value(r, experiment, metric) for r in runs))


def _score_matrix(runs: Sequence[Mapping], experiments: Sequence[str], metric: str,
                  scale: Mapping[str, float] | None = None) -> np.ndarray:
    """``(n_runs, n_experiments)`` scores of the runs that have a finite one on every experiment,
    each divided by ``scale[experiment]`` if given."""
    rows = []
    for r in runs:
        row = [_value(r, e, metric) for e in experiments]
        if all(_finite(v) for v in row):
            rows.append([v / scale[e] if scale else v for v, e in zip(row, experiments, strict=True)])
    return np.asarray(rows, dtype=float).reshape(len(rows), len(experiments))


def _pid_scale(pid: Mapping, experiments: Sequence[str], metric: str) -> dict[str, float] | None:
    """The PID's cost per experiment, or None unless it is there and positive for every one."""
    scale = {e: (pid.get(e) or {}).get(metric) for e in experiments}
    return scale if all(v is not None and v > 0 for v in scale.values()) else None


def aggregate(results: Mapping[str, Any], *, reps: int = RLIABLE_RESAMPLES) -> dict[str, Any]:
    """Per-arm statistics over seeds, arm differences and stability ranges.

    Parameters
    ----------
    results : mapping
        Loaded results (:func:`valve_torchrl.reporting.results.load_seeds_study`):
        ``{"experiments": [...], "runs": [{"arm", "seed", "name", "metrics": {experiment:
        {metric: value}}}], "pid": {experiment: {metric: value}}}``, optionally ``"stability"``
        (``{name: {"arm", "seed", "plant_fit_percent", "gm_db", "pm_deg"}}``), ``"missing"``
        (evaluations not found, passed through) and ``"fronts"`` (``{experiment: FrontierRun}``).
    reps : int, optional
        Bootstrap replications of the rliable intervals.

    Returns
    -------
    dict
        ``experiments``, ``metrics``; ``arms``: ``{arm: {"seeds", "experiments": {experiment:
        {"metrics": {metric: quartiles(...)}, "beats_pid": {"count", "n", "pid_iae"}, "iqm":
        {metric: iqm_interval(...)}, "nonfinite": {metric: count}}}, "overall": {metric:
        iqm_interval(...)}}}`` (a NaN or infinite value, a diverged evaluation, is counted in
        ``nonfinite`` and left out of every statistic; ``overall``:
        the IQM of the PID-normalised cost over all experiments, empty without the PID);
        ``pid``: the PID's metrics; ``differences``: per pair of :data:`ARM_PAIRS` present and
        experiment, :func:`bootstrap_median_difference` of the IAE plus ``a``, ``b``,
        ``experiment``, ``metric``, ``median_a``, ``median_b``; ``improvement``: per pair,
        metric of :data:`FEW_SEED_METRICS` and experiment (then :data:`ALL_EXPERIMENTS`),
        :func:`improvement_probability` plus ``a``, ``b``, ``experiment``, ``metric``;
        ``stability``: ``{arm: {"n", <key>: value_range(...)}}``; ``missing``; and the settings
        of both bootstraps (``bootstrap``, ``rliable``); ``front``: each seed's distance to the
        tracking-wear front where ``results["fronts"]`` has the experiment's frontier run
        (:func:`~valve_torchrl.analysis.front_comparison.seeds_front_distances`).
    """
    experiments = list(results.get("experiments") or [])
    pid = results.get("pid") or {}
    by_arm: dict[str, list[Mapping]] = {}
    for run in results.get("runs", []):
        by_arm.setdefault(run["arm"], []).append(run)

    arms = {}
    for arm, runs in sorted(by_arm.items()):
        exps = {}
        for expt in experiments:
            iaes = _values(runs, expt, "iae")
            pid_iae = (pid.get(expt) or {}).get("iae")
            exps[expt] = {  # NaN or inf (a diverged evaluation) counted in "nonfinite", not summarised
                "metrics": {k: quartiles([v for r in runs if (v := _value(r, expt, k)) is None or _finite(v)])
                            for k in AGG_METRICS},
                # n: every evaluated seed, a diverged one (no finite IAE) among those that do not beat it
                "beats_pid": {"count": None if pid_iae is None else int(sum(v < pid_iae for v in iaes)),
                              "n": len(iaes) + _nonfinite(runs, expt, "iae"), "pid_iae": pid_iae},
                "iqm": {k: iqm_interval(_values(runs, expt, k), reps=reps) for k in FEW_SEED_METRICS},
                "nonfinite": {k: _nonfinite(runs, expt, k) for k in AGG_METRICS},
            }
        overall = {}
        for k in FEW_SEED_METRICS:
            scale = _pid_scale(pid, experiments, k)
            if scale is not None and experiments:
                overall[k] = iqm_interval(_score_matrix(runs, experiments, k, scale), reps=reps)
        arms[arm] = {"seeds": sorted(int(r["seed"]) for r in runs), "experiments": exps, "overall": overall}

    diffs, improvement = [], []
    for a, b in ARM_PAIRS:
        if a not in arms or b not in arms:
            continue
        for expt in experiments:
            qa, qb = (arms[x]["experiments"][expt]["metrics"]["iae"] for x in (a, b))
            d = bootstrap_median_difference(qa["values"], qb["values"])
            diffs.append({"a": a, "b": b, "experiment": expt, "metric": "iae",
                          "median_a": qa["median"], "median_b": qb["median"], **d})
        for k in FEW_SEED_METRICS:
            for expt in experiments:
                p = improvement_probability(_values(by_arm[a], expt, k), _values(by_arm[b], expt, k), reps=reps)
                improvement.append({"a": a, "b": b, "experiment": expt, "metric": k, **p})
            if len(experiments) > 1:
                sa, sb = (_score_matrix(by_arm[x], experiments, k) for x in (a, b))
                improvement.append({"a": a, "b": b, "experiment": ALL_EXPERIMENTS, "metric": k,
                                    **improvement_probability(sa, sb, reps=reps)})

    stab: dict[str, Any] = {}
    for arm in arms:
        docs = [s for s in (results.get("stability") or {}).values() if s["arm"] == arm]
        if docs:
            stab[arm] = {"n": len(docs), **{k: value_range([s.get(k) for s in docs]) for k in STABILITY_KEYS}}
    return {"experiments": experiments, "metrics": list(AGG_METRICS), "arms": arms, "pid": pid,
            "differences": diffs, "improvement": improvement, "stability": stab,
            "missing": list(results.get("missing") or []),
            "front": seeds_front_distances(results.get("runs", []), experiments, results.get("fronts") or {}, pid),
            "bootstrap": {"confidence": CONFIDENCE, "n_resamples": BOOTSTRAP_RESAMPLES,
                          "method": BOOTSTRAP_METHOD, "random_state": BOOTSTRAP_SEED},
            "rliable": {"confidence": CONFIDENCE, "reps": reps, "method": RLIABLE_METHOD,
                        "random_state": BOOTSTRAP_SEED, "metrics": list(FEW_SEED_METRICS),
                        "overall_normalised_by": PID}}
