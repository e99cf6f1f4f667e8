"""The paper's findings as rules: each on hand-made numbers whose verdict is known, both ways."""

from __future__ import annotations

import numpy as np
import pytest

from valve_torchrl.analysis import findings as F


def m(**kw):
    """A metrics dict of one controller: SPEC section 3 keys, overridden by ``kw``."""
    base = {"iae": 1000.0, "ise": 1e4, "itae": 1e6, "overshoot_pct": None, "settling_time_s": None,
            "rise_time_s": None, "ss_error": 0.1, "valve_travel": 100.0, "valve_reversals": 10,
            "control_tv": 100.0}
    return {**base, **kw}


def summary(**kw):
    """A trace_summary entry of one controller."""
    base = {"y_max": 90.0, "y_top": 88.0, "r_max": 90.0, "r_mean": 63.5, "flat_top_share": 0.1, "lag_s": 5.0,
            "duration_s": 2000.0}
    return {**base, **kw}


# ----------------------------------------------------------------------------- Expt-1
PAPER_EXPT1 = {
    "pid": m(overshoot_pct=25.0, settling_time_s=690.0, valve_reversals=3, control_tv=80.0, settled=True),
    "ddpg": m(overshoot_pct=1.0, settling_time_s=230.0, valve_reversals=40, control_tv=300.0,
              ss_error=0.5, settled=True),
}
OPPOSITE_EXPT1 = {
    "pid": m(overshoot_pct=0.0, settling_time_s=150.0, valve_reversals=40, control_tv=300.0, settled=True),
    "ddpg": m(overshoot_pct=40.0, settling_time_s=2000.0, valve_reversals=3, control_tv=80.0,
              ss_error=20.0, settled=False),
}


@pytest.mark.parametrize("rule", [F.expt1_pid, F.expt1_rl, F.expt1_ripples])
def test_expt1_rules_both_ways(rule):
    assert rule(PAPER_EXPT1).verdict == "reproduced"
    assert rule(OPPOSITE_EXPT1).verdict == "not reproduced"


def test_expt1_pid_mixed_and_thresholds():
    # Overshoots, but settles far from 700 s.
    f = F.expt1_pid({"pid": m(overshoot_pct=30.0, settling_time_s=1500.0, settled=True)})
    assert f.verdict == "mixed"
    assert "30 %" in f.evidence and "1500 s" in f.evidence
    # The tolerance is relative to the paper's 700 s.
    edge = F.PAPER_PID_SETTLING_S * (1 + F.SETTLING_REL_TOL)
    assert F.expt1_pid({"pid": m(overshoot_pct=30.0, settling_time_s=edge - 1)}).verdict == "reproduced"
    assert F.expt1_pid({"pid": m(overshoot_pct=30.0, settling_time_s=edge + 1)}).verdict == "mixed"


def test_expt1_unsettled_run_does_not_count_as_settled():
    # A run that ends outside the band reports the run length; "settled" false must fail the check
    # even when that length happens to be near the paper's number.
    f = F.expt1_rl({"pid": m(settling_time_s=700.0),
                    "ddpg": m(overshoot_pct=0.0, settling_time_s=220.0, settled=False)})
    assert f.verdict == "mixed" and "not settled" in f.evidence


def test_expt1_not_run():
    assert F.expt1_pid(None).verdict == "not run"
    f = F.expt1_rl({"pid": PAPER_EXPT1["pid"]})  # no ddpg
    assert f.verdict == "not run" and "ddpg" in f.evidence
    # A null step-response metric (run without metrics.step_response) cannot be judged.
    assert F.expt1_pid({"pid": m(), "ddpg": m()}).verdict == "not run"


def doe(tv):
    """An Expt-1 DoE metrics dict with RL control_tv per case."""
    return {case: {"pid": m(), "ddpg": m(control_tv=v)} for case, v in tv.items()}


def test_expt1_doe_both_ways():
    delay_driven = doe({"L_low_friction_low": 50.0, "L_low_friction_high": 60.0,
                        "L_high_friction_low": 200.0, "L_high_friction_high": 210.0})
    friction_driven = doe({"L_low_friction_low": 100.0, "L_low_friction_high": 300.0,
                           "L_high_friction_low": 90.0, "L_high_friction_high": 310.0})
    assert F.expt1_doe(delay_driven).verdict == "reproduced"
    assert F.expt1_doe(friction_driven).verdict == "not reproduced"
    # main effects by hand: delay (200 + 210 - 50 - 60) / 2 = 150, friction (60 + 210 - 50 - 200) / 2 = 10
    assert "delay 150, friction 10" in F.expt1_doe(delay_driven).evidence
    assert F.expt1_doe({"L_low_friction_low": {"ddpg": m()}}).verdict == "not run"


# ------------------------------------------------------------------------ Expt-2 and 5
@pytest.mark.parametrize("rule", [F.expt2_tracking, F.expt5_tracking])
def test_tracking_both_ways(rule):
    good = {"pid": m(iae=1000.0), "ddpg": m(iae=500.0)}
    lags = {"pid": summary(lag_s=30.0), "ddpg": summary(lag_s=3.0)}
    assert rule(good, lags).verdict == "reproduced"
    bad = {"pid": m(iae=500.0), "ddpg": m(iae=1000.0)}
    assert rule(bad, {"pid": summary(lag_s=3.0), "ddpg": summary(lag_s=30.0)}).verdict == "not reproduced"
    assert rule(good, {"pid": summary(lag_s=3.0), "ddpg": summary(lag_s=30.0)}).verdict == "mixed"
    # Without a trace the lag is not checked: half the claim, so at best mixed (it read
    # "reproduced" on the IAE alone); within 5 % is not "better".
    unchecked = rule(good)
    assert unchecked.verdict == "mixed" and "lag not checked (no readable trace.csv) ?" in unchecked.evidence
    assert rule({"pid": m(iae=1000.0), "ddpg": m(iae=980.0)}).verdict == "not reproduced"
    assert rule(None).verdict == "not run"


def test_tracking_lag_recovers_a_known_delay():
    t = np.arange(0.0, 2000.0, 0.1)
    r = np.where((t // 200) % 2 == 0, 50.0, 80.0)
    for delay in (0.0, 17.0, 60.0):
        y = np.interp(t - delay, t, r)
        assert F.tracking_lag(t, r, y) == pytest.approx(delay, abs=F.LAG_STEP_S)


def test_trace_summary_flat_top():
    t = np.arange(0.0, 2000.0, 1.0)
    r = np.full_like(t, 80.0)
    clamped = np.minimum(np.linspace(0, 200, t.size), 35.0)
    s = F.trace_summary({"ddpg": {"t": t, "reference": r, "y": clamped}})["ddpg"]
    assert s["y_max"] == pytest.approx(35.0) and s["y_top"] == pytest.approx(35.0)
    assert s["r_max"] == 80.0 and s["r_mean"] == 80.0
    # y >= 0.95 * 35 = 33.25 from sample 333 onward (y = n / 10): 1 - 333/2000 of the samples
    assert s["flat_top_share"] == pytest.approx(1 - 333 / 2000, abs=2e-3)
    # Starting at rest at 50 and falling to the clamp: the top level is the clamp, not the start.
    fall = np.where(t < 50.0, 50.0, 35.0)
    s = F.trace_summary({"ddpg": {"t": t, "reference": r, "y": fall}})["ddpg"]
    assert (s["y_max"], s["y_top"]) == (50.0, 35.0)
    assert s["flat_top_share"] == pytest.approx(1 - 50 / 2000)


# ------------------------------------------------------------------------------ noise
EXPT2 = {"pid": m(iae=1000.0, valve_travel=100.0), "ddpg": m(iae=800.0, valve_travel=100.0)}


def test_noise_reference_both_ways():
    paper = {"pid": m(iae=1050.0, valve_travel=105.0), "ddpg": m(iae=1600.0, valve_travel=300.0)}
    assert F.noise_reference(paper, EXPT2).verdict == "reproduced"
    opposite = {"pid": m(iae=2000.0, valve_travel=300.0), "ddpg": m(iae=800.0, valve_travel=100.0)}
    assert F.noise_reference(opposite, EXPT2).verdict == "not reproduced"
    # RL follows the noise through its valve travel alone (IAE unchanged): still "follows".
    travel_only = {"pid": m(iae=1000.0, valve_travel=100.0), "ddpg": m(iae=800.0, valve_travel=200.0)}
    assert F.noise_reference(travel_only, EXPT2).verdict == "reproduced"
    assert F.noise_reference(paper, None).verdict == "not run"


def test_noise_plant_input_both_ways():
    paper = {"pid": m(iae=2000.0), "ddpg": m(iae=820.0)}
    assert F.noise_plant_input(paper, EXPT2).verdict == "reproduced"
    opposite = {"pid": m(iae=1010.0), "ddpg": m(iae=2400.0)}
    assert F.noise_plant_input(opposite, EXPT2).verdict == "not reproduced"
    both = {"pid": m(iae=2000.0), "ddpg": m(iae=2400.0)}
    assert F.noise_plant_input(both, EXPT2).verdict == "mixed"
    # The ratio threshold: PID x1.25 exactly is not "affected".
    edge = {"pid": m(iae=1000.0 * F.AFFECTED_IAE_RATIO), "ddpg": m(iae=800.0)}
    assert F.noise_plant_input(edge, EXPT2).verdict == "mixed"
    assert F.noise_plant_input(None, EXPT2).verdict == "not run"


@pytest.mark.parametrize("rule", [F.expt3c_alike, F.expt4_alike])
def test_affected_alike_both_ways(rule):
    # Both x2 (RL 1600 vs PID 2000: RL still tracks better for Expt-4's extra check).
    alike = {"pid": m(iae=2000.0), "ddpg": m(iae=1600.0)}
    assert rule(alike, EXPT2).verdict == "reproduced"
    # PID x0.6 (not affected), RL x1.5: spread 2.5, and RL worse than the PID for Expt-4's check.
    unaffected = {"pid": m(iae=600.0), "ddpg": m(iae=1200.0)}
    assert rule(unaffected, EXPT2).verdict == "not reproduced"
    unlike = {"pid": m(iae=1300.0), "ddpg": m(iae=4000.0)}  # x1.3 and x5: affected, not alike
    assert rule(unlike, EXPT2).verdict == "mixed"
    assert rule(alike, None).verdict == "not run"


def test_expt4_adds_the_tracking_check():
    alike_rl_worse = {"pid": m(iae=2000.0), "ddpg": m(iae=2100.0)}  # x2 and x2.625
    assert F.expt3c_alike(alike_rl_worse, EXPT2).verdict == "reproduced"
    assert F.expt4_alike(alike_rl_worse, EXPT2).verdict == "mixed"


# ----------------------------------------------------------------------------- Expt-6
def test_expt6_rl_clamp_both_ways():
    clamped = {"benchmark": {"ddpg": summary(y_max=50.0, y_top=35.5, r_max=90.0, flat_top_share=0.85)},
               "benchmark_low": {"ddpg": summary(y_max=34.0, y_top=34.0, r_max=36.0, flat_top_share=0.2)}}
    f = F.expt6_rl_clamp(clamped)
    assert f.verdict == "reproduced"
    # The flat-top check is skipped where the reference stays below the clamp (benchmark_low).
    assert f.evidence.count("of the run") == 1
    tracking = {"benchmark": {"ddpg": summary(y_max=91.0, y_top=88.0, r_max=90.0, flat_top_share=0.1)},
                "benchmark_low": {"ddpg": summary(y_max=45.0, y_top=44.0, r_max=36.0, flat_top_share=0.1)}}
    assert F.expt6_rl_clamp(tracking).verdict == "not reproduced"
    # A peak near 35 that is no flat top is only half of the claim.
    peak = {"benchmark": {"ddpg": summary(y_top=36.0, r_max=90.0, flat_top_share=0.1)}}
    assert F.expt6_rl_clamp(peak).verdict == "mixed"
    assert F.expt6_rl_clamp({}).verdict == "not run"


def test_expt6_pid_follows_both_ways():
    trace2 = {"pid": summary(r_mean=64.0)}
    m2 = {"pid": m(iae=1000.0)}  # 1000 / 64 per unit reference
    traces = {"benchmark": {"pid": summary(y_max=85.0, r_max=90.0, r_mean=64.0)},
              "benchmark_low": {"pid": summary(y_max=33.0, r_max=36.0, r_mean=25.6)}}
    large = {"benchmark": {"pid": m(iae=3000.0)}, "benchmark_low": {"pid": m(iae=1200.0)}}
    assert F.expt6_pid_follows(large, traces, m2, trace2).verdict == "reproduced"
    stuck = {"benchmark": {"pid": summary(y_max=35.0, r_max=90.0, r_mean=64.0)},
             "benchmark_low": {"pid": summary(y_max=20.0, r_max=36.0, r_mean=25.6)}}
    small = {"benchmark": {"pid": m(iae=1000.0)}, "benchmark_low": {"pid": m(iae=400.0)}}
    assert F.expt6_pid_follows(small, stuck, m2, trace2).verdict == "not reproduced"
    # benchmark_low: 400 / 25.6 = 15.6 per unit vs 15.6 in Expt-2, x1.0: not a large error.
    assert "x1 " in F.expt6_pid_follows(small, traces, m2, trace2).evidence
    assert F.expt6_pid_follows(large, traces, None, trace2).verdict == "not run"
    assert F.expt6_pid_follows(None, traces, m2, trace2).verdict == "not run"


# ------------------------------------------------------------------------------ overall
def test_valve_wear_both_ways_and_multi_case():
    gentle = {"pid": m(valve_travel=50.0, valve_reversals=2), "ddpg": m(valve_travel=90.0, valve_reversals=30)}
    harsh = {"pid": m(valve_travel=90.0, valve_reversals=30), "ddpg": m(valve_travel=50.0, valve_reversals=2)}
    multi_gentle = {"a": gentle, "b": gentle}
    res = {"expt1_constant": gentle, "expt2_benchmark": gentle, "expt1_doe": multi_gentle, "expt5_arbitrary": harsh}
    f = F.valve_wear(res)
    assert f.verdict == "reproduced" and "3/4" in f.evidence
    assert F.valve_wear({"expt2_benchmark": harsh, "expt5_arbitrary": harsh}).verdict == "not reproduced"
    # Less travel but more reversals everywhere: the weaker check only.
    split = {"pid": m(valve_travel=50.0, valve_reversals=30), "ddpg": m(valve_travel=90.0, valve_reversals=2)}
    assert F.valve_wear({"expt2_benchmark": split}).verdict == "mixed"
    # Multi-case experiments are summed over cases: 40 + 40 < 30 + 60 travel.
    summed = {"a": {"pid": m(valve_travel=40.0, valve_reversals=1), "ddpg": m(valve_travel=30.0, valve_reversals=5)},
              "b": {"pid": m(valve_travel=40.0, valve_reversals=1), "ddpg": m(valve_travel=60.0, valve_reversals=5)}}
    assert F.valve_wear({"expt6_perturbation": summed}).verdict == "reproduced"
    assert F.valve_wear({"expt2_benchmark": {"pid": m()}}).verdict == "not run"
    assert F.valve_wear({}).verdict == "not run"


# ------------------------------------------------------------- beyond the paper: the front
def hand_front(pid_iae=35780.0):
    """A frontier run of three front members (travel 10, 100, 1000 at IAE 30000, 20000, 10000):
    linear in log10(travel), the front's IAE at travel 10**2.5 is 15000."""
    from valve_torchrl.analysis.front_comparison import FrontierRun

    pts = [{"iae": c, "valve_travel": w} for c, w in ((30000.0, 10.0), (20000.0, 100.0), (10000.0, 1000.0),
                                                       (40000.0, 50.0))]
    return FrontierRun.from_json({"points": pts, "front_travel": [0, 1, 2],
                                  "named": {"pid": {"iae": pid_iae, "valve_travel": 123.4}}}, source="hand")


FRONT_PID = m(iae=35780.0, valve_travel=123.4)


@pytest.mark.parametrize(("rule", "expt"), [(F.expt1_front, "expt1_constant"), (F.expt2_front, "expt2_benchmark"),
                                            (F.expt5_front, "expt5_arbitrary")])
def test_beats_front_both_ways(rule, expt):
    mid = 10 ** 2.5
    ahead = rule({"pid": FRONT_PID, "ddpg": m(iae=12000.0, valve_travel=mid)}, hand_front())
    assert ahead.verdict == "reproduced"
    assert "RL IAE 12000 at travel 316.2 vs the front's 15000 there (x0.8)" in ahead.evidence
    assert "the front reaches that IAE at travel 631" in ahead.evidence  # 10**2.8
    behind = rule({"pid": FRONT_PID, "ddpg": m(iae=19000.0, valve_travel=mid)}, hand_front())
    assert behind.verdict == "not reproduced" and "(x1.267)" in behind.evidence
    # 5 % better is required: 0.96 of the front is beyond it, yet not counted as beating it.
    assert rule({"pid": FRONT_PID, "ddpg": m(iae=0.96 * 15000.0, valve_travel=mid)}, hand_front()).verdict \
        == "not reproduced"
    assert rule({"pid": FRONT_PID, "ddpg": m(iae=0.95 * 15000.0, valve_travel=mid)}, hand_front()).verdict \
        == "reproduced"
    # Not run: no frontier, a frontier of another config, RL gentler than every member, RL absent.
    no = rule({"pid": FRONT_PID, "ddpg": m(iae=12000.0, valve_travel=mid)}, None)
    assert no.verdict == "not run" and f"frontier/{expt}/frontier.json missing" in no.evidence
    other = rule({"pid": FRONT_PID, "ddpg": m(iae=12000.0, valve_travel=mid)}, hand_front(pid_iae=30000.0))
    assert other.verdict == "not run" and "another experiment config" in other.evidence
    gentle = rule({"pid": FRONT_PID, "ddpg": m(iae=12000.0, valve_travel=5.0)}, hand_front())
    assert gentle.verdict == "not run" and "not comparable" in gentle.evidence
    assert rule({"pid": FRONT_PID}, hand_front()).verdict == "not run"
    assert rule({}, hand_front()).verdict == "not run"


def test_evaluate_findings_reads_the_fronts():
    mid = 10 ** 2.5
    res = {"expt2_benchmark": {"pid": FRONT_PID, "ddpg": m(iae=12000.0, valve_travel=mid)},
           "expt5_arbitrary": {"pid": FRONT_PID, "ddpg": m(iae=19000.0, valve_travel=mid)}}
    out = {f.key: f.verdict for f in F.evaluate_findings(res, {}, {"expt2_benchmark": hand_front(),
                                                                   "expt5_arbitrary": hand_front()})}
    assert (out["expt1_front"], out["expt2_front"], out["expt5_front"]) == ("not run", "reproduced",
                                                                            "not reproduced")
    assert F.evaluate_findings(res)[-2].verdict == "not run"  # no fronts given


# ------------------------------------------------------------------------------- all
def test_evaluate_findings_on_nothing_is_all_not_run():
    out = F.evaluate_findings({})
    assert len(out) == 16 and {f.verdict for f in out} == {"not run"}
    assert len({f.key for f in out}) == len(out)
    assert all(f.rule and f.claim for f in out)


def test_evaluate_findings_verdicts_are_valid_and_come_from_numbers():
    res = {"expt1_constant": PAPER_EXPT1, "expt2_benchmark": EXPT2}
    out = {f.key: f for f in F.evaluate_findings(res)}
    assert out["expt1_pid"].verdict == "reproduced"
    assert out["expt1_pid"].evidence != ""
    assert all(f.verdict in F.VERDICTS for f in out.values())
    flipped = {f.key: f for f in F.evaluate_findings({"expt1_constant": OPPOSITE_EXPT1})}
    assert flipped["expt1_pid"].verdict == "not reproduced"


def test_fmt_number():
    assert F.fmt_number(None) == "n/a"
    assert F.fmt_number(True) == "yes"
    assert F.fmt_number(12) == "12"
    assert F.fmt_number(12345.6) == "12346"
    assert F.fmt_number(12.3456) == "12.35"
    assert F.fmt_number(float("inf")) == "\u221e"
    assert F.fmt_number(float("nan")) == "n/a"


def test_registry_lists_every_rule_once_in_the_papers_order():
    keys = [rule.key for rule, _ in F.FINDINGS]
    assert keys == [f.key for f in F.evaluate_findings({})] and len(set(keys)) == len(keys)
    assert keys[:4] == ["expt1_pid", "expt1_rl", "expt1_ripples", "expt1_doe"]
    # The paper's claims end with the overall one; the claims beyond the paper follow.
    assert keys[12:] == ["overall_valve_wear", "expt1_front", "expt2_front", "expt5_front"]
    # The traces the rules read are traces the evaluation writes: one per single-case experiment
    # or per case of a multi-case one (the registry's cases).
    from valve_torchrl import paper

    for key in F.TRACES:
        name, _, case = key.partition("/")
        assert case in paper.experiment(name).cases if case else not paper.experiment(name).cases, key


def test_paper_numbers_come_from_the_registry():
    from valve_torchrl import paper

    # Thresholds are the paper's printed values (its figures), never our results.
    assert (F.PAPER_PID_SETTLING_S, F.PAPER_RL_SETTLING_S, F.CLAMP_LEVEL) == (700.0, 220.0, 35.0)
    assert "about 700 s" in paper.experiment("expt1_constant").paper
    assert "about 220 s" in paper.experiment("expt1_constant").paper
    assert "about 35" in paper.experiment("expt6_perturbation").paper
