"""Seeds aggregate: statistics on hand-made metric values (no training, no evaluation runs)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from valve_torchrl.analysis import aggregate as A


def run(arm, seed, **iae_by_expt):
    """One ``evaluate_runs`` entry with the given IAE per experiment (other metrics derived)."""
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


def test_quartiles_by_hand():
    q = A.quartiles([4.0, 1.0, 3.0, 2.0])
    # numpy's linear interpolation on 1, 2, 3, 4: positions 0.75, 1.5, 2.25
    assert (q["median"], q["q25"], q["q75"], q["n"]) == (2.5, 1.75, 3.25, 4)
    q = A.quartiles([5.0, None, 1.0, 3.0])  # None (n/a) skipped: 1, 3, 5
    assert (q["median"], q["q25"], q["q75"], q["n"]) == (3.0, 2.0, 4.0, 3)
    assert A.quartiles([None, None])["median"] is None


def test_aggregate_medians_iqr_and_beat_counts(results):
    agg = A.aggregate(results)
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


def test_beats_pid_without_pid_is_unknown(results):
    results["pid"] = {}
    agg = A.aggregate(results)
    assert agg["arms"]["graded"]["experiments"]["expt1_constant"]["beats_pid"]["count"] is None


def test_bootstrap_ci_contains_true_difference_for_separated_samples():
    rng = np.random.default_rng(1)
    a = 100.0 + rng.normal(0.0, 1.0, 20)
    b = 50.0 + rng.normal(0.0, 1.0, 20)
    d = A.bootstrap_median_difference(a, b)
    assert d["ci_low"] <= 50.0 <= d["ci_high"]
    assert d["excludes_zero"] is True
    assert d["difference"] == pytest.approx(np.median(a) - np.median(b))
    # The interval is reproducible (fixed random_state).
    assert A.bootstrap_median_difference(a, b) == d


def test_bootstrap_ci_contains_zero_for_identical_distributions():
    rng = np.random.default_rng(2)
    a, b = rng.normal(10.0, 2.0, 10), rng.normal(10.0, 2.0, 10)
    d = A.bootstrap_median_difference(a, b)
    assert d["ci_low"] <= 0.0 <= d["ci_high"]
    assert d["excludes_zero"] is False
    same = A.bootstrap_median_difference(a, a)
    assert same["difference"] == 0.0 and same["ci_low"] <= 0.0 <= same["ci_high"]


def test_bootstrap_needs_two_seeds_per_arm():
    d = A.bootstrap_median_difference([1.0], [2.0, 3.0])
    assert d["ci_low"] is None and "reason" in d
    assert d["difference"] == -1.5


def test_aggregate_differences_graded_minus_direct(results):
    agg = A.aggregate(results)
    diffs = {d["experiment"]: d for d in agg["differences"]}
    assert set(diffs) == set(EXPTS)
    d = diffs["expt1_constant"]
    assert (d["a"], d["b"]) == ("graded", "direct")
    assert d["difference"] == pytest.approx(2.5 - 20.0)
    assert d["ci_low"] <= d["difference"] <= d["ci_high"]
    # One arm alone: no difference to report.
    only = dict(results, runs=[r for r in results["runs"] if r["arm"] == "graded"])
    assert A.aggregate(only)["differences"] == []


def test_stability_across_seeds(results):
    results["stability"] = {
        "graded_s0": {"arm": "graded", "seed": 0, "plant_fit_percent": 90.0, "gm_db": 10.0, "pm_deg": 60.0},
        "graded_s1": {"arm": "graded", "seed": 1, "plant_fit_percent": 80.0, "gm_db": float("inf"), "pm_deg": 50.0},
        "graded_s2": {"arm": "graded", "seed": 2, "plant_fit_percent": 70.0, "gm_db": 12.0, "pm_deg": 40.0},
    }
    s = A.aggregate(results)["stability"]
    assert set(s) == {"graded"}
    assert s["graded"]["plant_fit_percent"] == {"n": 3, "median": 80.0, "min": 70.0, "max": 90.0, "n_infinite": 0}
    assert s["graded"]["gm_db"]["median"] == 12.0 and s["graded"]["gm_db"]["n_infinite"] == 1


def test_write_tables(results, tmp_path):
    agg = A.aggregate(results)
    js, md = A.write_tables(agg, tmp_path)
    doc = json.loads(js.read_text())
    assert doc["arms"]["graded"]["experiments"]["expt1_constant"]["metrics"]["iae"]["median"] == 2.5
    text = md.read_text()
    assert "2.5 [1.75, 3.25]" in text  # graded IAE on Expt-1
    assert "| graded | 4 |" in text and "2/4" in text
    assert "## Arm differences" in text and "graded - direct" in text
    assert "No `stability/" in text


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
    runs = A.find_training_runs(tmp_path)
    assert [r.name for r in runs] == ["direct_s0", "graded_s0", "graded_s1"]
    assert runs[2].run_dir == tmp_path / "2_graded_s1"
    assert runs[0].policy == tmp_path / "1_direct_s0" / "policy.pt"


def test_evaluate_runs_reads_existing_results(tmp_path):
    # Results already on disk are read, not recomputed (so nothing here runs a simulation).
    runs = [A.TrainingRun("graded", 0, tmp_path, tmp_path / "policy.pt")]
    for name, ctrl in (("pid", "pid"), ("graded_s0", "ddpg")):
        d = tmp_path / "out" / "eval" / name / "expt2_benchmark"
        d.mkdir(parents=True)
        (d / "metrics.json").write_text(json.dumps({ctrl: {"iae": 7.0 if ctrl == "pid" else 3.0}}))
    res = A.evaluate_runs(runs, tmp_path / "out", experiments=["expt2_benchmark"])
    assert res["pid"]["expt2_benchmark"]["iae"] == 7.0
    assert res["runs"][0]["metrics"]["expt2_benchmark"]["iae"] == 3.0


def test_compose_evaluate_inside_and_outside_a_running_app(compose_cfg):
    from hydra.core.global_hydra import GlobalHydra

    cfg = A.compose_evaluate(["experiment=expt2_benchmark", "controllers=[ddpg]", "policy=/x/p.pt"])
    assert cfg.experiment == "expt2_benchmark" and cfg.policy == "/x/p.pt"
    assert not GlobalHydra.instance().is_initialized()
    # Inside an app: GlobalHydra initialised (here by compose_cfg's initialize) is put back.
    from hydra import initialize_config_dir

    from valve_torchrl.config import CONF_DIR

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        before = GlobalHydra.instance().hydra
        cfg = A.compose_evaluate(["experiment=expt5_arbitrary"])
        assert cfg.experiment == "expt5_arbitrary"
        assert GlobalHydra.instance().hydra is before


def test_quote_override_values():
    assert A._quote("/runs/a_b/policy.pt") == "/runs/a_b/policy.pt"
    assert A._quote("/my runs/p=1.pt") == "'/my runs/p=1.pt'"
    odd = "/my runs/it's=1.pt"
    assert A.compose_evaluate([f"policy={A._quote(odd)}"]).policy == odd
