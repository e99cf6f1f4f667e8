"""Seeds aggregate: statistics on hand-made metric values, and the study read from disk.

No training and no evaluation run here: the values are made by hand, and the expected numbers are
computed by hand or by plain numpy in the test (quartiles, trimmed means, pair counts), never by
the code under test.
"""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest

from valve_torchrl.analysis import aggregate as A
from valve_torchrl.analysis import statistics as S
from valve_torchrl.formatting import fmt_number
from valve_torchrl.reporting import results as L
from valve_torchrl.reporting.aggregate import (
    render_markdown,
    write_aggregate,
    write_seeds_aggregate,
)

REPS = 200  # rliable replications in tests (the app's 2000 take seconds per statistic)
AGG_REPS = 25  # the aggregate's tests check its points and bookkeeping; the intervals are tested above
aggregate = functools.partial(A.aggregate, reps=AGG_REPS)


def run(arm, seed, **iae_by_expt):
    """One loaded run with the given IAE per experiment (other metrics derived)."""
    metrics = {e: {"iae": v, "settling_time_s": 100.0 + seed if e == "expt1_constant" else None,
                   "overshoot_pct": 1.0 * seed if e == "expt1_constant" else None,
                   "valve_travel": 10.0 * (seed + 1)} for e, v in iae_by_expt.items()}
    return {"arm": arm, "seed": seed, "name": f"{arm}_s{seed}", "policy": "p.pt", "metrics": metrics}


EXPTS = ["expt1_constant", "expt2_benchmark"]


@pytest.fixture
def results():
    graded = [run("graded", s, expt1_constant=v, expt2_benchmark=v + 1) for s, v in enumerate([1.0, 2.0, 3.0, 4.0])]
    direct = [run("direct", s, expt1_constant=v, expt2_benchmark=v) for s, v in enumerate([10.0, 20.0, 30.0])]
    pid = {"expt1_constant": {"iae": 2.5, "settling_time_s": 700.0, "overshoot_pct": 20.0, "valve_travel": 5.0},
           "expt2_benchmark": {"iae": 25.0, "settling_time_s": None, "overshoot_pct": None, "valve_travel": 6.0}}
    return {"experiments": EXPTS, "runs": graded + direct, "pid": pid}


# --------------------------------------------------------------- median, IQR, bootstrap
def test_quartiles_by_hand():
    q = S.quartiles([4.0, 1.0, 3.0, 2.0])
    # numpy's linear interpolation on 1, 2, 3, 4: positions 0.75, 1.5, 2.25
    assert (q["median"], q["q25"], q["q75"], q["n"]) == (2.5, 1.75, 3.25, 4)
    q = S.quartiles([5.0, None, 1.0, 3.0])  # None (n/a) skipped: 1, 3, 5
    assert (q["median"], q["q25"], q["q75"], q["n"]) == (3.0, 2.0, 4.0, 3)
    assert S.quartiles([None, None])["median"] is None
    # NaN (a diverged value) skipped as None is: 1, 3, 5; it used to make every statistic NaN
    q = S.quartiles([5.0, float("nan"), 1.0, 3.0])
    assert (q["median"], q["q25"], q["q75"], q["n"], q["values"]) == (3.0, 2.0, 4.0, 3, [5.0, 1.0, 3.0])


def test_value_range_skips_nan_and_counts_the_infinite():
    r = S.value_range([6.0, float("nan"), float("inf"), 2.0, None])  # 2, 6, inf: median 6
    assert (r["n"], r["median"], r["min"], r["max"], r["n_infinite"]) == (3, 6.0, 2.0, float("inf"), 1)


def test_aggregate_medians_iqr_and_beat_counts(results):
    agg = aggregate(results)
    g = agg["arms"]["graded"]["experiments"]
    d = agg["arms"]["direct"]["experiments"]
    assert agg["arms"]["graded"]["seeds"] == [0, 1, 2, 3]
    assert g["expt1_constant"]["metrics"]["iae"]["median"] == 2.5
    assert g["expt1_constant"]["metrics"]["iae"]["q25"] == 1.75
    assert g["expt1_constant"]["metrics"]["iae"]["q75"] == 3.25
    assert d["expt1_constant"]["metrics"]["iae"]["median"] == 20.0
    assert d["expt1_constant"]["metrics"]["iae"]["q25"] == 15.0
    # valve travel 10, 20, 30, 40 -> median 25
    assert g["expt1_constant"]["metrics"]["valve_travel"]["median"] == 25.0
    # settling time 100..103 -> median 101.5; n/a off Expt-1
    assert g["expt1_constant"]["metrics"]["settling_time_s"]["median"] == 101.5
    assert g["expt2_benchmark"]["metrics"]["settling_time_s"]["median"] is None
    # PID IAE 2.5: graded 1 and 2 beat it; 25 on Expt-2: graded 2..5 all, direct 10 and 20.
    assert g["expt1_constant"]["beats_pid"] == {"count": 2, "n": 4, "pid_iae": 2.5}
    assert d["expt1_constant"]["beats_pid"]["count"] == 0
    assert g["expt2_benchmark"]["beats_pid"]["count"] == 4
    assert d["expt2_benchmark"]["beats_pid"]["count"] == 2


@pytest.mark.parametrize(("nan", "inf"), [(math.nan, math.inf), (None, None)])
def test_a_diverged_seed_is_counted_not_scored(nan, inf, results):
    """A NaN IAE (a diverged evaluation) is no score for rliable: the statistics run on the finite
    seeds, the table counts the non-finite one, and nothing raises. On disk the JSON writer stores
    NaN and inf as null (the second case): that null was silently dropped, counted nowhere."""
    results["runs"][1]["metrics"]["expt1_constant"]["iae"] = nan  # graded seed 1 (IAE 2)
    results["runs"][2]["metrics"]["expt2_benchmark"]["valve_travel"] = inf  # graded seed 2
    agg = aggregate(results)
    g = agg["arms"]["graded"]["experiments"]
    assert g["expt1_constant"]["nonfinite"]["iae"] == 1 and g["expt1_constant"]["nonfinite"]["valve_travel"] == 0
    assert g["expt2_benchmark"]["nonfinite"]["valve_travel"] == 1
    assert g["expt1_constant"]["metrics"]["iae"]["median"] == 3.0  # 1, 3, 4
    assert g["expt1_constant"]["iqm"]["iae"]["n_runs"] == 3  # seeds 0, 2, 3: IAE 1, 3, 4
    assert g["expt1_constant"]["beats_pid"] == {"count": 1, "n": 4, "pid_iae": 2.5}  # only IAE 1 < 2.5, of 4
    assert agg["arms"]["graded"]["overall"]["iae"]["n_runs"] == 3  # seed 1 lacks a finite Expt-1 score
    assert not any(agg["arms"]["direct"]["experiments"]["expt1_constant"]["nonfinite"].values())
    d = next(x for x in agg["differences"] if x["experiment"] == "expt1_constant")
    assert d["median_a"] == 3.0 and d["ci_low"] is not None  # graded's finite seeds against direct's
    md = render_markdown(agg)
    assert "Not finite (a diverged evaluation; left out of the statistics): graded: 1 IAE" in md


def test_beats_pid_without_pid_is_unknown(results):
    results["pid"] = {}
    agg = aggregate(results)
    assert agg["arms"]["graded"]["experiments"]["expt1_constant"]["beats_pid"]["count"] is None
    assert agg["arms"]["graded"]["overall"] == {}  # nothing to normalise by


def test_bootstrap_ci_contains_true_difference_for_separated_samples():
    rng = np.random.default_rng(1)
    a = 100.0 + rng.normal(0.0, 1.0, 20)
    b = 50.0 + rng.normal(0.0, 1.0, 20)
    d = S.bootstrap_median_difference(a, b)
    assert d["ci_low"] <= 50.0 <= d["ci_high"]
    assert d["excludes_zero"] is True
    assert d["difference"] == pytest.approx(np.median(a) - np.median(b))
    # The interval is reproducible (fixed random_state).
    assert S.bootstrap_median_difference(a, b) == d


def test_bootstrap_ci_contains_zero_for_identical_distributions():
    rng = np.random.default_rng(2)
    a, b = rng.normal(10.0, 2.0, 10), rng.normal(10.0, 2.0, 10)
    d = S.bootstrap_median_difference(a, b)
    assert d["ci_low"] <= 0.0 <= d["ci_high"]
    assert d["excludes_zero"] is False
    same = S.bootstrap_median_difference(a, a)
    assert same["difference"] == 0.0 and same["ci_low"] <= 0.0 <= same["ci_high"]


def test_bootstrap_needs_two_seeds_per_arm():
    d = S.bootstrap_median_difference([1.0], [2.0, 3.0])
    assert d["ci_low"] is None and "reason" in d
    assert d["difference"] == -1.5


def test_aggregate_differences_graded_minus_direct(results):
    agg = aggregate(results)
    diffs = {d["experiment"]: d for d in agg["differences"]}
    assert set(diffs) == set(EXPTS)
    d = diffs["expt1_constant"]
    assert (d["a"], d["b"]) == ("graded", "direct")
    assert d["difference"] == pytest.approx(2.5 - 20.0)
    assert d["ci_low"] <= d["difference"] <= d["ci_high"]
    # One arm alone: no difference to report.
    only = dict(results, runs=[r for r in results["runs"] if r["arm"] == "graded"])
    assert aggregate(only)["differences"] == [] and aggregate(only)["improvement"] == []


def test_stability_across_seeds(results):
    results["stability"] = {
        "graded_s0": {"arm": "graded", "seed": 0, "plant_fit_percent": 90.0, "gm_db": 10.0, "pm_deg": 60.0},
        "graded_s1": {"arm": "graded", "seed": 1, "plant_fit_percent": 80.0, "gm_db": float("inf"), "pm_deg": 50.0},
        "graded_s2": {"arm": "graded", "seed": 2, "plant_fit_percent": 70.0, "gm_db": 12.0, "pm_deg": 40.0},
    }
    s = aggregate(results)["stability"]
    assert set(s) == {"graded"}
    assert s["graded"]["plant_fit_percent"] == {"n": 3, "median": 80.0, "min": 70.0, "max": 90.0, "n_infinite": 0}
    assert s["graded"]["gm_db"]["median"] == 12.0 and s["graded"]["gm_db"]["n_infinite"] == 1


def test_an_infinite_margin_reads_infinite_after_the_json_round_trip():
    """The JSON writer stores inf as null; the report renders the aggregate from the JSON, where a
    range of (6, inf, inf) read "n/a [6, n/a]" while aggregate.md (from memory) read "∞ [6, ∞]"."""
    from valve_torchrl.io import jsonable
    from valve_torchrl.reporting.tables import range_cell

    r = S.value_range([6.0, float("inf"), float("inf")])
    assert range_cell(r) == "\u221e [6, \u221e]"
    assert range_cell(json.loads(json.dumps(jsonable(r)))) == "\u221e [6, \u221e]"
    assert range_cell(json.loads(json.dumps(jsonable(S.value_range([None]))))) == "n/a"


# ------------------------------------------------------------------ rliable: IQM
def trimmed_by_hand(values):
    """The middle of sorted values, floor(n/4) dropped at each end (scipy's trim_mean(0.25))."""
    v = sorted(values)
    k = len(v) // 4
    return sum(v[k:len(v) - k]) / (len(v) - 2 * k)


@pytest.mark.parametrize(("values", "iqm"), [
    ([1.0, 2.0, 3.0, 4.0, 100.0], 3.0),  # 5 seeds: the middle 3, the outlier dropped
    ([4.0, 1.0, 3.0, 2.0], 2.5),  # 4 seeds: the middle 2
    ([7.0, 1.0, 5.0, 3.0, 9.0, 11.0, 13.0, 1000.0], 8.0),  # 8 seeds: 5, 7, 9, 11
    ([2.0, 4.0, 9.0], 5.0),  # 3 seeds: floor(3/4) = 0 dropped, the plain mean
])
def test_iqm_of_a_hand_made_table(values, iqm):
    got = S.iqm_interval(values, reps=REPS)
    assert got["iqm"] == pytest.approx(iqm) == pytest.approx(trimmed_by_hand(values))
    assert got["ci_low"] <= got["iqm"] <= got["ci_high"]
    assert min(values) <= got["ci_low"] and got["ci_high"] <= max(values)  # an IQM of resampled seeds
    assert (got["n_runs"], got["n_tasks"]) == (len(values), 1)


def test_iqm_pools_runs_and_tasks():
    scores = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0]])  # 4 runs x 2 tasks
    # 8 values pooled: 1 2 3 4 10 20 30 40 -> drop 2 at each end -> (3 + 4 + 10 + 20) / 4
    assert S.iqm_interval(scores, reps=REPS)["iqm"] == pytest.approx(37.0 / 4)


def test_stratified_bootstrap_resamples_runs_within_each_task():
    # Each task's runs agree, the tasks differ: resampling runs within a task changes nothing, so
    # the stratified interval is the point itself. A bootstrap that mixed the tasks would not be.
    scores = np.array([[1.0, 50.0, 100.0]] * 5)
    got = S.iqm_interval(scores, reps=REPS)
    assert got["iqm"] == pytest.approx(trimmed_by_hand([1.0] * 5 + [50.0] * 5 + [100.0] * 5))
    assert got["ci_low"] == pytest.approx(got["iqm"]) and got["ci_high"] == pytest.approx(got["iqm"])


def test_one_seed_has_no_interval():
    got = S.iqm_interval([5.0], reps=REPS)
    assert got["iqm"] == 5.0 and got["ci_low"] is None and "reason" in got
    assert S.iqm_interval(np.zeros((0, 1)), reps=REPS)["iqm"] is None
    with pytest.raises(ValueError, match="finite"):
        S.iqm_interval([1.0, math.nan], reps=REPS)


# -------------------------------------------------- rliable: probability of improvement
def p_better_by_hand(a, b):
    """P(a random a < a random b), ties half: every pair counted (costs: lower is better)."""
    wins = sum(1.0 if x < y else 0.5 if x == y else 0.0 for x in a for y in b)
    return wins / (len(a) * len(b))


def test_probability_of_improvement_counted_by_hand():
    a, b = [1.0, 2.0, 3.0], [2.0, 4.0]
    # pairs a<b: (1,2) (1,4) (2,4) (3,4) win, (2,2) tie, (3,2) loss -> (4 + 0.5) / 6
    got = S.improvement_probability(a, b, reps=REPS)
    assert got["probability"] == pytest.approx(0.75) == pytest.approx(p_better_by_hand(a, b))
    assert got["ci_low"] <= got["probability"] <= got["ci_high"]
    assert 0.0 <= got["ci_low"] and got["ci_high"] <= 1.0
    # Rewards instead of costs: higher is better, the complement here (no ties across).
    assert S.improvement_probability(a, b, lower_is_better=False, reps=REPS)["probability"] == pytest.approx(0.25)


def test_probability_of_improvement_documented_behaviour():
    rng = np.random.default_rng(3)
    a, b = rng.normal(0.0, 1.0, 5), rng.normal(0.5, 1.0, 6)
    p_ab = S.improvement_probability(a, b, reps=REPS)["probability"]
    p_ba = S.improvement_probability(b, a, reps=REPS)["probability"]
    assert p_ab + p_ba == pytest.approx(1.0)  # U statistics of the two orders sum to n_a n_b
    assert p_ab == pytest.approx(p_better_by_hand(a, b))
    same = S.improvement_probability(a, a, reps=REPS)
    assert same["probability"] == 0.5  # rliable: identical samples are exactly even
    # Separated arms: a always better; every resample agrees.
    sep = S.improvement_probability([1.0, 2.0, 3.0], [10.0, 11.0], reps=REPS)
    assert (sep["probability"], sep["ci_low"], sep["ci_high"]) == (1.0, 1.0, 1.0)


def test_probability_of_improvement_averages_tasks():
    a = np.array([[1.0, 5.0], [2.0, 6.0], [3.0, 7.0]])  # 3 runs x 2 tasks
    b = np.array([[2.0, 1.0], [4.0, 2.0]])
    by_task = [p_better_by_hand(a[:, t], b[:, t]) for t in range(2)]  # 0.75 and 0
    got = S.improvement_probability(a, b, reps=REPS)
    assert got["probability"] == pytest.approx(np.mean(by_task)) == pytest.approx(0.375)
    assert got["n_tasks"] == 2
    with pytest.raises(ValueError, match="tasks"):
        S.improvement_probability(a, b[:, :1], reps=REPS)


def test_rliable_intervals_are_reproducible_and_leave_numpy_alone():
    # rliable resamples with NumPy's legacy global generator; the caller's use of it must not move.
    np.random.seed(123)  # noqa: NPY002
    expected_next = np.random.random()  # noqa: NPY002
    np.random.seed(123)  # noqa: NPY002
    first = S.improvement_probability([1.0, 4.0, 2.0, 8.0], [3.0, 5.0, 7.0], reps=REPS)
    iqm = S.iqm_interval([1.0, 4.0, 2.0, 8.0, 9.0], reps=REPS)
    assert np.random.random() == expected_next  # noqa: NPY002  (the caller's generator is untouched)
    assert S.improvement_probability([1.0, 4.0, 2.0, 8.0], [3.0, 5.0, 7.0], reps=REPS) == first
    assert S.iqm_interval([1.0, 4.0, 2.0, 8.0, 9.0], reps=REPS) == iqm


def test_aggregate_few_seed_statistics(results):
    agg = aggregate(results)
    g, d = agg["arms"]["graded"], agg["arms"]["direct"]
    assert g["experiments"]["expt1_constant"]["iqm"]["iae"]["iqm"] == pytest.approx(2.5)  # 1..4: 2, 3
    assert d["experiments"]["expt1_constant"]["iqm"]["iae"]["iqm"] == pytest.approx(20.0)  # 3 seeds: mean
    assert g["experiments"]["expt2_benchmark"]["iqm"]["valve_travel"]["iqm"] == pytest.approx(25.0)
    # All experiments: each run's IAE over the PID's (2.5 on Expt-1, 25 on Expt-2), pooled.
    graded_norm = [v / 2.5 for v in (1, 2, 3, 4)] + [v / 25.0 for v in (2, 3, 4, 5)]
    assert g["overall"]["iae"]["iqm"] == pytest.approx(trimmed_by_hand(graded_norm))
    assert g["overall"]["iae"]["n_tasks"] == 2 and g["overall"]["iae"]["n_runs"] == 4
    imp = {(p["experiment"], p["metric"]): p for p in agg["improvement"]}
    assert set(imp) == {(e, k) for e in [*EXPTS, A.ALL_EXPERIMENTS] for k in A.FEW_SEED_METRICS}
    assert imp["expt1_constant", "iae"]["probability"] == 1.0  # every graded IAE below every direct one
    # travel: graded 10, 20, 30, 40 against direct 10, 20, 30 (lower is better), counted by hand
    travel_g, travel_d = [10.0, 20.0, 30.0, 40.0], [10.0, 20.0, 30.0]
    assert imp["expt2_benchmark", "valve_travel"]["probability"] == pytest.approx(p_better_by_hand(travel_g, travel_d))
    assert imp[A.ALL_EXPERIMENTS, "valve_travel"]["probability"] == pytest.approx(p_better_by_hand(travel_g, travel_d))
    assert agg["rliable"]["reps"] == AGG_REPS and agg["rliable"]["method"] == "percentile"


def test_a_run_missing_an_experiment_is_left_out_of_the_pooled_statistics(results):
    del results["runs"][0]["metrics"]["expt2_benchmark"]  # graded seed 0 lacks Expt-2
    g = aggregate(results)["arms"]["graded"]
    assert g["experiments"]["expt1_constant"]["iqm"]["iae"]["n_runs"] == 4
    assert g["experiments"]["expt2_benchmark"]["iqm"]["iae"]["n_runs"] == 3
    assert g["overall"]["iae"]["n_runs"] == 3


# --------------------------------------------------------------------------- rendering
def test_write_tables(results, tmp_path):
    agg = aggregate(results)
    js, md = write_aggregate(agg, tmp_path)
    doc = json.loads(js.read_text())
    assert doc["arms"]["graded"]["experiments"]["expt1_constant"]["metrics"]["iae"]["median"] == 2.5
    text = md.read_text()
    assert text == render_markdown(doc)  # the JSON holds everything the table shows
    assert "2.5 [1.75, 3.25]" in text  # graded IAE on Expt-1
    assert "| graded | 4 |" in text and "2/4" in text
    assert "## Arm differences" in text and "graded - direct" in text
    assert "No `stability/" in text
    assert "## Few-seed statistics (rliable)" in text and "### Probability of improvement" in text
    assert "| expt1_constant | graded vs direct | 1 [1, 1] |" in text


# ------------------------------------------------------------------------ from disk
def test_find_training_runs(tmp_path):
    def make(sub, arm, seed, policy=True):
        d = tmp_path / sub
        d.mkdir(parents=True)
        (d / "training.json").write_text(json.dumps({"curriculum": arm, "seed": seed, "stages": []}))
        if policy:
            (d / "policy.pt").write_bytes(b"x")

    make("0_graded_s0", "graded", 0)
    make("1_direct_s0", "direct", 0)
    make("2_graded_s1", "graded", 1)
    make("3_graded_s2", "graded", 2, policy=False)  # unfinished: skipped
    make("4_graded_s1", "graded", 1)  # duplicate (arm, seed): skipped
    (tmp_path / "5_broken").mkdir()
    (tmp_path / "5_broken" / "training.json").write_text("{not json")
    runs = L.find_training_runs(tmp_path)
    assert [r.name for r in runs] == ["direct_s0", "graded_s0", "graded_s1"]
    assert runs[2].run_dir == tmp_path / "2_graded_s1"
    assert runs[0].policy == tmp_path / "1_direct_s0" / "policy.pt"


def seeds_study(root, iae, *, skip=()):
    """A study as ``make reproduce-seeds`` leaves it: train/ jobs, eval/ per run and the PID."""
    for i, ((arm, seed), by_expt) in enumerate(iae.items()):
        d = root / "train" / f"{i}_curriculum:{arm}+seed:{seed}"
        d.mkdir(parents=True)
        (d / "training.json").write_text(json.dumps({"curriculum": arm, "seed": seed, "stages": []}))
        (d / "policy.pt").write_bytes(b"x")
        for expt, v in by_expt.items():
            if (f"{arm}_s{seed}", expt) in skip:
                continue
            e = root / "eval" / f"{arm}_s{seed}" / expt
            e.mkdir(parents=True)
            (e / "metrics.json").write_text(json.dumps({"ddpg": {"iae": v, "valve_travel": 2 * v}}))
    for expt, v in {"expt1_constant": 50.0, "expt2_benchmark": 60.0}.items():
        e = root / "eval" / "pid" / expt
        e.mkdir(parents=True)
        (e / "metrics.json").write_text(json.dumps({"pid": {"iae": v, "valve_travel": 1.0}}))


STUDY = {("graded", 0): {"expt2_benchmark": 3.0, "expt1_constant": 1.0},
         ("graded", 1): {"expt2_benchmark": 5.0, "expt1_constant": 2.0},
         ("direct", 0): {"expt2_benchmark": 4.0, "expt1_constant": 7.0}}


def test_load_seeds_study_reads_the_evaluations_on_disk(tmp_path):
    seeds_study(tmp_path, STUDY)
    stab = tmp_path / "stability" / "graded_s1"
    stab.mkdir(parents=True)
    (stab / "stability.json").write_text(json.dumps({"P": {"fit_percent": 80.0}, "gm_db": None, "gm_infinite": True,
                                                    "pm_deg": 45.0, "pm_infinite": False}))
    res = L.load_seeds_study(tmp_path)
    assert res["experiments"] == ["expt1_constant", "expt2_benchmark"]  # found, in the paper's order
    assert [r["name"] for r in res["runs"]] == ["direct_s0", "graded_s0", "graded_s1"]
    assert res["runs"][2]["metrics"]["expt2_benchmark"]["iae"] == 5.0
    assert res["pid"]["expt1_constant"]["iae"] == 50.0 and res["missing"] == []
    assert res["stability"] == {"graded_s1": {"arm": "graded", "seed": 1, "plant_fit_percent": 80.0,
                                              "gm_db": math.inf, "pm_deg": 45.0}}
    # One experiment asked for: only it.
    assert L.load_seeds_study(tmp_path, ["expt2_benchmark"])["experiments"] == ["expt2_benchmark"]


def test_missing_evaluations_are_listed_not_invented(tmp_path):
    seeds_study(tmp_path, STUDY, skip={("graded_s1", "expt2_benchmark")})
    res = L.load_seeds_study(tmp_path)
    assert "expt2_benchmark" not in res["runs"][2]["metrics"]
    assert res["missing"] == [{"name": "graded_s1", "experiment": "expt2_benchmark",
                               "path": str(tmp_path / "eval" / "graded_s1" / "expt2_benchmark" / "metrics.json")}]
    paths = write_seeds_aggregate(tmp_path)
    agg = json.loads(paths["json"].read_text())
    assert agg["arms"]["graded"]["experiments"]["expt2_benchmark"]["metrics"]["iae"]["values"] == [3.0]
    assert "## Missing evaluations" in paths["md"].read_text() and "`graded_s1` on `expt2_benchmark`" in paths["md"].read_text()


def test_a_study_without_evaluations_is_a_clear_error(tmp_path):
    seeds_study(tmp_path, {("graded", 0): {}})
    with pytest.raises(FileNotFoundError, match=r"no evaluation of the 1 training runs .*make reproduce-seeds"):
        L.load_seeds_study(tmp_path)
    assert not (tmp_path / "aggregate").exists()  # nothing written
    with pytest.raises(FileNotFoundError, match="no training.json with a policy.pt"):
        L.load_seeds_study(tmp_path / "nothing")


def test_an_evaluation_of_another_controller_is_refused(tmp_path):
    seeds_study(tmp_path, STUDY)
    (tmp_path / "eval" / "graded_s0" / "expt1_constant" / "metrics.json").write_text(json.dumps({"pid": {"iae": 1.0}}))
    with pytest.raises(KeyError, match=r"no controller 'ddpg'.*controllers=\[ddpg\]"):
        L.load_seeds_study(tmp_path)


def test_training_runs_listing_for_the_makefile(tmp_path, capsys):
    seeds_study(tmp_path, STUDY)
    assert L.main(["training-runs", str(tmp_path / "train")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split("\t")[0] for ln in lines] == ["direct_s0", "graded_s0", "graded_s1"]
    assert lines[1].split("\t")[1] == str(tmp_path / "train" / "0_curriculum:graded+seed:0")


def test_distance_to_the_front_from_disk(tmp_path):
    """Each seed placed against a hand-made frontier.json of Expt-2 (values computed here)."""
    seeds_study(tmp_path, STUDY)
    # Front members at travel 1, 10, 100 with IAE 8, 4, 2, and one dominated member; its PID is
    # the study's PID (IAE 60 at travel 1), so the two runs simulated the same experiment.
    pts = [{"iae": c, "valve_travel": w} for c, w in ((8.0, 1.0), (4.0, 10.0), (2.0, 100.0), (9.0, 5.0))]
    f = tmp_path / "frontier" / "expt2_benchmark"
    f.mkdir(parents=True)
    (f / "frontier.json").write_text(json.dumps({"experiment": "expt2_benchmark", "points": pts,
                                                 "front_travel": [0, 1, 2],
                                                 "named": {"pid": {"iae": 60.0, "valve_travel": 1.0}}}))
    (f / "frontier.png").write_bytes(b"\x89PNG")
    paths = write_seeds_aggregate(tmp_path)
    front = json.loads(paths["json"].read_text())["front"]

    def ratio(iae):  # the seeds' travel is 2 x IAE; the front's IAE there, linear in log10(travel)
        return iae / (8.0 - 4.0 * math.log10(2 * iae))

    graded = front["arms"]["graded"]["expt2_benchmark"]
    assert graded["iae_ratio"]["values"] == pytest.approx([ratio(3.0), ratio(5.0)])  # 0.614 and 1.25
    assert graded["iae_ratio"]["median"] == pytest.approx((ratio(3.0) + ratio(5.0)) / 2)
    assert graded["beyond"] == {"count": 1, "n": 2}
    direct = front["arms"]["direct"]["expt2_benchmark"]
    assert direct["iae_ratio"]["values"] == pytest.approx([ratio(4.0)]) and direct["beyond"] == {"count": 1, "n": 1}
    # IAE 5 at travel 10: the front reaches IAE 5 a quarter of the way from travel 1 to 10 (log10).
    assert graded["travel_ratio"]["values"][1] == pytest.approx(10.0 / 10 ** 0.75)
    assert front["experiments"]["expt1_constant"]["status"] == "no frontier run"
    md = paths["md"].read_text()
    assert "## Distance to the tracking-wear front" in md
    assert f"| expt2_benchmark | graded | {fmt_number(graded['iae_ratio']['median'])} [" in md and "| 1/2 |" in md
    assert "![expt2_benchmark: every seed against the front](../frontier/expt2_benchmark/frontier.png)" in md
    assert "- `expt1_constant`: no frontier run" in md
