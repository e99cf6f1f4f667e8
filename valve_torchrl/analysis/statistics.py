"""Statistics over seeds: quartiles, bootstrap intervals and rliable's few-seed estimates.

A training recipe is judged on a handful of seeds (3 to 10 here), so every summary comes with
its uncertainty. Two families, each from a well-kept library:

- the median with a bootstrap confidence interval (``scipy.stats.bootstrap``, percentile method,
  seeded): :func:`median_ci` for one sample, :func:`bootstrap_median_difference` for the
  difference of two arms' medians; :func:`quartiles` and :func:`value_range` describe a sample;
- what Agarwal et al. (2021, "Deep RL at the Edge of the Statistical Precipice") recommend for
  few runs, computed by their library **rliable**: the interquartile mean with a stratified
  bootstrap interval (:func:`iqm_interval`) and the probability of improvement of one arm over
  another with its interval (:func:`improvement_probability`).

Conventions (ours, **reading**): scores are arrays ``(n_runs, n_tasks)``; a task is an
experiment, so a stratified bootstrap resamples runs within each experiment, never across. Our
metrics (IAE, valve travel) are costs: *better* is *lower*, so :func:`improvement_probability`
hands rliable the negated costs. rliable's IQM is ``scipy.stats.trim_mean(..., 0.25)`` over all
values: it drops ``floor(n / 4)`` values at each end and averages the rest (5 seeds: the middle
3), not an interpolated quartile mean. Fewer than :data:`MIN_BOOTSTRAP_SEEDS` runs give no
interval (``ci_low``/``ci_high`` None, with a ``reason``).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from scipy import stats

__all__ = [
    "BOOTSTRAP_METHOD",
    "BOOTSTRAP_RESAMPLES",
    "BOOTSTRAP_SEED",
    "CONFIDENCE",
    "MIN_BOOTSTRAP_SEEDS",
    "RLIABLE_METHOD",
    "RLIABLE_RESAMPLES",
    "bootstrap_median_difference",
    "improvement_probability",
    "iqm_interval",
    "median_ci",
    "quartiles",
    "value_range",
]

CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 9999
#: Percentile, not BCa: BCa's jackknife acceleration is undefined for the median of a few tied
#: values, and the percentile interval is what rliable reports for the same kind of study.
BOOTSTRAP_METHOD = "percentile"
BOOTSTRAP_SEED = 0
MIN_BOOTSTRAP_SEEDS = 2
#: rliable's bootstrap: percentile intervals as in Agarwal et al.; 2000 replications, rliable's
#: own choice for its probability-of-improvement intervals (each replication of that statistic
#: runs one Mann-Whitney U test per task, so 50000 would take minutes).
RLIABLE_METHOD = "percentile"
RLIABLE_RESAMPLES = 2000


def _finite(values: Sequence[float | None]) -> np.ndarray:
    return np.asarray([x for x in values if x is not None and not math.isnan(x)], dtype=float)


# ------------------------------------------------------------------------- description
def quartiles(values: Sequence[float | None]) -> dict[str, Any]:
    """Median and interquartile range of `values` (None and NaN skipped).

    NaN is a diverged value (``plant.metrics.trace_facts`` of a NaN trace): it has no place in a
    median, and leaving it in made every statistic NaN, so one diverged seed blanked its arm.
    ``n`` counts the values kept; a caller that must count the others compares it with its seeds.

    Returns
    -------
    dict
        ``{"n", "median", "q25", "q75", "values"}``; the statistics are None when no value is
        left (a metric that does not apply). Quartiles use numpy's default linear interpolation.
    """
    v = _finite(values)
    if v.size == 0:
        return {"n": 0, "median": None, "q25": None, "q75": None, "values": []}
    q25, med, q75 = np.percentile(v, [25, 50, 75])
    return {"n": int(v.size), "median": float(med), "q25": float(q25), "q75": float(q75),
            "values": v.tolist()}


def value_range(values: Sequence[float | None]) -> dict[str, Any]:
    """Median, min and max of `values` (None and NaN skipped) and how many are infinite.

    Returns
    -------
    dict
        ``{"n", "median", "min", "max", "n_infinite"}``; None statistics when no value is left.
    """
    v = _finite(values)
    if v.size == 0:
        return {"n": 0, "median": None, "min": None, "max": None, "n_infinite": 0}
    return {"n": int(v.size), "median": float(np.median(v)), "min": float(v.min()),
            "max": float(v.max()), "n_infinite": int(np.isinf(v).sum())}


# ----------------------------------------------------------------- median and bootstrap
def _median_difference(a, b, axis=-1):
    return np.median(a, axis=axis) - np.median(b, axis=axis)


def bootstrap_median_difference(a: Sequence[float], b: Sequence[float], *,
                                confidence: float = CONFIDENCE, n_resamples: int = BOOTSTRAP_RESAMPLES,
                                method: str = BOOTSTRAP_METHOD, seed: int = BOOTSTRAP_SEED) -> dict[str, Any]:
    """Bootstrap CI of ``median(a) - median(b)`` for two independent samples.

    Parameters
    ----------
    a, b : sequence of float
        Per-seed values of two arms, shapes ``(n_a,)`` and ``(n_b,)``. The arms are resampled
        independently (seed ``s`` of one arm has nothing to do with seed ``s`` of the other).
    confidence, n_resamples, method, seed : optional
        ``scipy.stats.bootstrap`` settings; the generator is seeded, so the interval is
        reproducible.

    Returns
    -------
    dict
        ``{"difference", "ci_low", "ci_high", "confidence", "method", "n_resamples", "n_a",
        "n_b", "excludes_zero"}``; the interval is None (with ``reason``) when an arm has fewer
        than :data:`MIN_BOOTSTRAP_SEEDS` values.
    """
    a, b = (np.asarray([x for x in s if x is not None], dtype=float) for s in (a, b))
    out: dict[str, Any] = {"difference": float(_median_difference(a, b)) if a.size and b.size else None,
                           "ci_low": None, "ci_high": None, "confidence": confidence, "method": method,
                           "n_resamples": n_resamples, "n_a": int(a.size), "n_b": int(b.size),
                           "excludes_zero": None}
    if min(a.size, b.size) < MIN_BOOTSTRAP_SEEDS:
        out["reason"] = f"needs at least {MIN_BOOTSTRAP_SEEDS} seeds per arm"
        return out
    res = stats.bootstrap((a, b), _median_difference, vectorized=True, paired=False,
                          n_resamples=n_resamples, confidence_level=confidence, method=method,
                          random_state=np.random.default_rng(seed))
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    out.update(ci_low=lo, ci_high=hi, excludes_zero=bool(lo > 0 or hi < 0))
    return out


def median_ci(values: Sequence[float | None], *, confidence: float = CONFIDENCE,
              n_resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED) -> dict[str, Any]:
    """Median of `values` (None and NaN skipped) with a bootstrap CI of the median over them.

    Returns
    -------
    dict
        ``{"n", "median", "ci_low", "ci_high", "values"}``. The interval is None with fewer than
        :data:`MIN_BOOTSTRAP_SEEDS` values; with all values equal it is that value (no spread to
        resample).
    """
    v = _finite(values)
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


# ------------------------------------------------------------------------------ rliable
@contextlib.contextmanager
def _global_numpy_seed(seed: int) -> Iterator[None]:
    # Fence (rliable 1.2.0, arch 7.2): rliable's StratifiedBootstrap.update_indices draws its
    # resampling indices from NumPy's *global* generator (np.random.choice); the random_state it
    # accepts reaches only arch's base class, and arch 7 deprecates that argument. So the interval
    # is made reproducible by seeding the global generator for the call, and the caller's global
    # state is put back afterwards, so nothing outside sees a difference.
    state = np.random.get_state()  # noqa: NPY002  (the legacy global generator is rliable's)
    np.random.seed(seed)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


def _scores(scores) -> np.ndarray:
    s = np.asarray(scores, dtype=float)
    if s.ndim == 1:
        s = s[:, None]
    if s.ndim != 2:
        raise ValueError(f"scores: expected shape (n_runs, n_tasks), got {s.shape}")
    if not np.all(np.isfinite(s)):
        raise ValueError("scores: every score must be finite (drop the runs without one first)")
    return s


def _interval(score_dict, func, *, confidence: float, reps: int, seed: int) -> tuple[float, float]:
    from rliable import library

    with _global_numpy_seed(seed):
        _, cis = library.get_interval_estimates(score_dict, func, method=RLIABLE_METHOD, reps=reps,
                                                confidence_interval_size=confidence)
    (ci,) = cis.values()
    lo, hi = np.asarray(ci, dtype=float).reshape(2, -1)[:, 0]
    return float(lo), float(hi)


def _iqm_vector(scores: np.ndarray) -> np.ndarray:
    from rliable import metrics

    return np.array([metrics.aggregate_iqm(scores)])


def iqm_interval(scores, *, confidence: float = CONFIDENCE, reps: int = RLIABLE_RESAMPLES,
                 seed: int = BOOTSTRAP_SEED) -> dict[str, Any]:
    """Interquartile mean of `scores` with rliable's stratified bootstrap CI.

    Parameters
    ----------
    scores : array_like, shape (n_runs, n_tasks) or (n_runs,)
        One score per run and task (a 1-D array is one task); finite.
    confidence, reps, seed : optional
        Interval coverage, bootstrap replications and seed (the interval is reproducible).

    Returns
    -------
    dict
        ``{"iqm", "ci_low", "ci_high", "n_runs", "n_tasks"}``: rliable's
        ``metrics.aggregate_iqm`` over all runs and tasks, and the percentile interval of
        ``library.get_interval_estimates`` (runs resampled within each task). No runs: every
        statistic None; fewer than :data:`MIN_BOOTSTRAP_SEEDS` runs: no interval (``reason``).
    """
    from rliable import metrics

    s = _scores(scores)
    out: dict[str, Any] = {"iqm": None, "ci_low": None, "ci_high": None, "n_runs": int(s.shape[0]),
                           "n_tasks": int(s.shape[1])}
    if s.shape[0] == 0:
        out["reason"] = "no runs"
        return out
    out["iqm"] = float(metrics.aggregate_iqm(s))
    if s.shape[0] < MIN_BOOTSTRAP_SEEDS:
        out["reason"] = f"needs at least {MIN_BOOTSTRAP_SEEDS} seeds"
        return out
    out["ci_low"], out["ci_high"] = _interval({"x": s}, _iqm_vector, confidence=confidence, reps=reps,
                                              seed=seed)
    return out


def improvement_probability(a, b, *, lower_is_better: bool = True, confidence: float = CONFIDENCE,
                            reps: int = RLIABLE_RESAMPLES, seed: int = BOOTSTRAP_SEED) -> dict[str, Any]:
    """Probability that a run of arm `a` does better than a run of arm `b`, with rliable's CI.

    Parameters
    ----------
    a, b : array_like, shapes (n_a, n_tasks) and (n_b, n_tasks), or 1-D (one task)
        Scores of the two arms on the same tasks, in the same task order; finite.
    lower_is_better : bool, optional
        True for costs such as IAE (rliable's statistic is for rewards, so the costs are negated).
    confidence, reps, seed : optional
        As :func:`iqm_interval`.

    Returns
    -------
    dict
        ``{"probability", "ci_low", "ci_high", "n_a", "n_b", "n_tasks"}``. ``probability`` is
        rliable's ``metrics.probability_of_improvement``: per task the Mann-Whitney U statistic
        over ``n_a * n_b`` (the share of pairs in which `a` is better, a tie counting half;
        exactly 0.5 for identical samples), averaged over tasks. The interval resamples each arm
        independently, runs within tasks (``StratifiedIndependentBootstrap``). An empty arm: None;
        fewer than :data:`MIN_BOOTSTRAP_SEEDS` runs in an arm: no interval (``reason``).
    """
    from rliable import metrics

    sa, sb = _scores(a), _scores(b)
    if sa.shape[1] != sb.shape[1]:
        raise ValueError(f"improvement_probability: a has {sa.shape[1]} tasks and b {sb.shape[1]}")
    out: dict[str, Any] = {"probability": None, "ci_low": None, "ci_high": None, "n_a": int(sa.shape[0]),
                           "n_b": int(sb.shape[0]), "n_tasks": int(sa.shape[1])}
    if min(sa.shape[0], sb.shape[0]) == 0:
        out["reason"] = "an arm has no runs"
        return out
    x, y = (-sa, -sb) if lower_is_better else (sa, sb)
    out["probability"] = float(metrics.probability_of_improvement(x, y))
    if min(sa.shape[0], sb.shape[0]) < MIN_BOOTSTRAP_SEEDS:
        out["reason"] = f"needs at least {MIN_BOOTSTRAP_SEEDS} seeds per arm"
        return out
    out["ci_low"], out["ci_high"] = _interval({"a,b": [x, y]}, metrics.probability_of_improvement,
                                              confidence=confidence, reps=reps, seed=seed)
    return out
