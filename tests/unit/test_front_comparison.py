"""RL against the tracking-wear front, on a small hand-made frontier.json (values computed here).

The front below has three members, travel 10, 100 and 1000 at IAE 30000, 20000 and 10000, plus two
dominated ones. Read linearly in log10(travel), it gives 15000 at travel 10**2.5, and IAE 12000
at travel 10**2.8.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from valve_torchrl.analysis import front_comparison as FC
from valve_torchrl.analysis import frontier as FR

PID_M = {"iae": 35780.0, "valve_travel": 123.4}
MID = 10 ** 2.5  # halfway, in log10, between the front members at 100 and 1000


def frontier_doc(pid=PID_M, policies=()):
    """A frontier.json as the app writes it (only the keys the report reads)."""
    travel = [10.0, 100.0, 1000.0, 50.0, 500.0]
    iae = [30000.0, 20000.0, 10000.0, 40000.0, 25000.0]
    points = [{"Kp": 0.1 * (i + 1), "Ki": 0.01, "iae": c, "valve_travel": w, "valve_reversals": 1.0}
              for i, (c, w) in enumerate(zip(iae, travel, strict=True))]
    named = {} if pid is None else {"pid": dict(pid)}
    for i, p in enumerate(policies):
        named[f"policy_{i}"] = dict(p)
    return {"experiment": "expt2_benchmark", "family": "pi", "mode": "grid", "n_members": 5, "points": points,
            "front_travel": [0, 1, 2], "front_reversals": [0], "named": named}


def run(**kw):
    return FC.FrontierRun.from_json(frontier_doc(**kw), source="frontier/expt2_benchmark/frontier.json")


def test_front_is_read_from_front_travel():
    fr = run()
    assert fr.front.wear.tolist() == [10.0, 100.0, 1000.0]
    assert fr.front.cost.tolist() == [30000.0, 20000.0, 10000.0]
    # The same front as the definition's, from the points alone.
    pts = frontier_doc()["points"]
    ref = FR.front_of([p["iae"] for p in pts], [p["valve_travel"] for p in pts])
    assert fr.front.wear.tolist() == ref.wear.tolist() and (fr.family, fr.n_members) == ("pi", 5)
    bad = frontier_doc()
    bad["front_travel"] = [2, 0]
    with pytest.raises(ValueError, match="not sorted"):
        FC.FrontierRun.from_json(bad)


def test_rl_beyond_the_front():
    c = FC.compare_with_front({"iae": 12000.0, "valve_travel": MID}, run(), PID_M)
    assert c["status"] is None and c["consistency"] == "checked"
    assert c["front_iae"] == pytest.approx(15000.0)
    assert c["iae_ratio"] == pytest.approx(0.8)
    # IAE 12000 lies 0.8 of the way from 20000 (travel 100) to 10000 (travel 1000): travel 10**2.8.
    assert c["front_travel"] == pytest.approx(10 ** 2.8)
    assert c["travel_ratio"] == pytest.approx(10 ** 2.5 / 10 ** 2.8)
    assert c["beats"] is True and c["beyond"] is True


def test_rl_behind_the_front():
    c = FC.compare_with_front({"iae": 19000.0, "valve_travel": MID}, run(), PID_M)
    assert c["iae_ratio"] == pytest.approx(19000.0 / 15000.0)
    assert c["front_travel"] == pytest.approx(10 ** 2.1)  # 0.1 of the way from 20000 to 10000
    assert c["travel_ratio"] == pytest.approx(10 ** 0.4)
    assert c["beats"] is False and c["beyond"] is False


def test_the_threshold_is_five_percent():
    assert FC.FRONT_IAE_RATIO_MAX == 0.95
    at = FC.compare_with_front({"iae": 0.95 * 15000.0, "valve_travel": MID}, run(), PID_M)
    over = FC.compare_with_front({"iae": 0.951 * 15000.0, "valve_travel": MID}, run(), PID_M)
    assert at["beats"] is True and over["beats"] is False and over["beyond"] is True  # beyond, not by 5 %


def test_above_the_largest_travel_the_front_holds_and_better_than_every_member():
    c = FC.compare_with_front({"iae": 5000.0, "valve_travel": 5000.0}, run(), PID_M)
    assert c["front_iae"] == 10000.0 and c["iae_ratio"] == 0.5
    # no member reaches IAE 5000 at any travel: the front "never" gets there, a travel ratio of 0
    assert c["front_travel"] is None and c["travel_ratio"] == 0.0
    assert c["beats"] is True


def test_seeds_that_beat_the_fronts_best_count_in_the_travel_ratio():
    """Seeds at IAE 8000 and 9000 (below the front's best, 10000) used to have no travel ratio, so the
    median over seeds was the third seed's alone, 2.51: the one seed behind the front."""
    runs = [{"arm": "graded", "seed": s, "name": f"graded_s{s}", "metrics": {"expt2_benchmark": {"iae": c, "valve_travel": w}}}
            for s, (c, w) in enumerate([(8000.0, 2000.0), (9000.0, 2000.0), (19000.0, MID)])]
    g = FC.seeds_front_distances(runs, ["expt2_benchmark"], {"expt2_benchmark": run()},
                                 {"expt2_benchmark": PID_M})["arms"]["graded"]["expt2_benchmark"]
    # the third: IAE 19000 needs travel 10**2.1 on the front, so 10**2.5 / 10**2.1 = 10**0.4
    assert g["travel_ratio"]["values"] == pytest.approx([0.0, 0.0, 10 ** 0.4])
    assert g["travel_ratio"]["median"] == 0.0 and g["beyond"] == {"count": 2, "n": 3}


def test_a_null_metric_in_an_evaluation_is_not_run_not_a_crash():
    """The JSON writer stores a diverged NaN as null: the headline divided None by the PID's IAE."""
    for rl in ({"iae": None, "valve_travel": 500.0}, {"iae": 12000.0, "valve_travel": None}, {"iae": 12000.0}):
        (row,) = FC.headline({"expt2_benchmark": {"ddpg": rl, "pid": PID_M}}, {"expt2_benchmark": run()},
                             ["expt2_benchmark"])
        assert row["rl"] is None and row["rl_over_pid"] is None and row["rl_front"]["status"] == "RL not evaluated"


def test_below_the_gentlest_member_is_not_comparable():
    for travel in (5.0, 0.0):
        c = FC.compare_with_front({"iae": 5000.0, "valve_travel": travel}, run(), PID_M)
        assert c["status"].startswith("not comparable") and "below the front's smallest, 10" in c["status"]
        assert c["front_iae"] is None and c["beats"] is None


def test_a_frontier_of_another_config_is_refused_naming_both_numbers():
    other = {"iae": 35780.0 * (1 + 1e-5), "valve_travel": 123.4}
    c = FC.compare_with_front({"iae": 12000.0, "valve_travel": MID}, run(pid=other), PID_M)
    assert c["status"] is not None and "another experiment config" in c["status"]
    assert repr(other["iae"]) in c["status"] and "35780.0" in c["status"]
    assert c["beats"] is None
    # Within the tolerance (the same computation, rounding apart) it is compared.
    near = {"iae": 35780.0 * (1 + 1e-9), "valve_travel": 123.4}
    assert FC.compare_with_front({"iae": 12000.0, "valve_travel": MID}, run(pid=near), PID_M)["status"] is None
    # No PID in the frontier run: compared, and said to be unchecked.
    c = FC.compare_with_front({"iae": 12000.0, "valve_travel": MID}, run(pid=None), PID_M)
    assert c["status"] is None and c["consistency"].startswith("unchecked")


def test_missing_inputs():
    assert FC.compare_with_front({"iae": 1.0, "valve_travel": 1.0}, None)["status"] == "no frontier run"
    assert FC.compare_with_front(None, run())["status"] == "RL not evaluated"


def test_headline_rows_by_hand():
    results = {"expt2_benchmark": {"ddpg": {"iae": 12000.0, "valve_travel": MID}, "pid": PID_M},
               "expt5_arbitrary": {"pid": PID_M}}
    rows = FC.headline(results, {"expt2_benchmark": run()})
    assert [r["experiment"] for r in rows] == list(FC.EXPERIMENTS)
    e1, e2, e5 = rows
    assert e1["rl"] is None and e1["rl_front"]["status"] == "no frontier run" and e1["frontier"] is None
    assert e2["rl_over_pid"]["iae"] == pytest.approx(12000.0 / 35780.0)
    assert e2["rl_over_pid"]["valve_travel"] == pytest.approx(MID / 123.4)
    assert e2["rl_front"]["front_iae"] == pytest.approx(15000.0)
    # The PID at travel 123.4: log10 123.4 = 2.0913, so 20000 - 10000 * 0.0913 = 19087.
    frac = math.log10(123.4) - 2.0
    assert e2["pid_front"]["front_iae"] == pytest.approx(20000.0 - 10000.0 * frac)
    assert e2["frontier"] == {"family": "pi", "mode": "grid", "n_members": 5,
                              "source": "frontier/expt2_benchmark/frontier.json"}
    assert e5["rl"] is None and e5["rl_over_pid"] is None


def test_seeds_distance_to_the_front_by_hand():
    def seed(arm, s, iae, travel=MID):
        return {"arm": arm, "seed": s, "name": f"{arm}_s{s}",
                "metrics": {"expt2_benchmark": {"iae": iae, "valve_travel": travel}}}

    runs = [seed("graded", 0, 12000.0), seed("graded", 1, 16500.0), seed("graded", 2, 19500.0),
            seed("direct", 0, 9000.0), seed("direct", 1, 13500.0), seed("direct", 2, 9000.0, travel=5.0)]
    out = FC.seeds_front_distances(runs, ["expt2_benchmark", "expt5_arbitrary"], {"expt2_benchmark": run()},
                                   {"expt2_benchmark": PID_M})
    graded = out["arms"]["graded"]["expt2_benchmark"]
    # IAE ratios 0.8, 1.1, 1.3: median 1.1, quartiles (numpy's linear) 0.95 and 1.2; one beyond.
    assert graded["iae_ratio"]["median"] == pytest.approx(1.1)
    assert (graded["iae_ratio"]["q25"], graded["iae_ratio"]["q75"]) == pytest.approx((0.95, 1.2))
    assert graded["beyond"] == {"count": 1, "n": 3} and graded["not_placed"] == []
    # Travel ratios: travel 10**2.5 over the travel the front needs for each IAE.
    needs = [10 ** (2 + (20000.0 - v) / 10000.0) for v in (12000.0, 16500.0, 19500.0)]
    assert graded["travel_ratio"]["values"] == pytest.approx([MID / n for n in needs])
    direct = out["arms"]["direct"]["expt2_benchmark"]
    assert direct["iae_ratio"]["values"] == pytest.approx([0.6, 0.9]) and direct["beyond"] == {"count": 2, "n": 2}
    assert [x["name"] for x in direct["not_placed"]] == ["direct_s2"]  # travel 5: below the front
    assert out["experiments"]["expt5_arbitrary"]["status"] == "no frontier run"
    assert out["experiments"]["expt2_benchmark"] == {"status": None, "consistency": "checked",
                                                     "source": "frontier/expt2_benchmark/frontier.json",
                                                     "n_policies": 0}
    # A frontier of another config: no distances, the reason instead.
    off = FC.seeds_front_distances(runs, ["expt2_benchmark"], {"expt2_benchmark": run()},
                                   {"expt2_benchmark": {"iae": 1.0, "valve_travel": 1.0}})
    assert off["arms"] == {} and "another experiment config" in off["experiments"]["expt2_benchmark"]["status"]


def test_policies_in_order():
    fr = run(policies=[{"label": f"p{i}", "iae": 1.0, "valve_travel": 1.0} for i in range(12)])
    assert [p["label"] for p in fr.policies()] == [f"p{i}" for i in range(12)]  # policy_10 after policy_9
    assert np.isfinite(fr.front.cost).all()


def test_the_makefile_runs_the_frontier_of_the_headline_experiments():
    from valve_torchrl.config import CONF_DIR

    makefile = (CONF_DIR.parent / "Makefile").read_text()
    (line,) = [ln for ln in makefile.splitlines() if ln.startswith("FRONTIER_EXPERIMENTS :=")]
    assert tuple(line.split(":=")[1].strip().split(",")) == FC.EXPERIMENTS
    (line,) = [ln for ln in makefile.splitlines() if ln.startswith("SEEDS_EXPERIMENTS ?=")]
    assert tuple(line.split("?=")[1].strip().split(",")) == FC.EXPERIMENTS  # the seeds' fronts: the same


def test_a_front_filed_under_another_experiment_is_left_out(tmp_path, caplog):
    """Expt-5's frontier.json copied to frontier/expt2_benchmark/ was read as Expt-2's front (the PID
    check, the only guard, is skipped for a frontier run without a PID)."""
    import json
    import logging

    from valve_torchrl.reporting.results import load_fronts

    for folder, expt in (("expt2_benchmark", "expt5_arbitrary"), ("expt5_arbitrary", "expt5_arbitrary")):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "frontier.json").write_text(json.dumps({**frontier_doc(pid=None), "experiment": expt}))
    with caplog.at_level(logging.ERROR, logger="valve_torchrl.reporting.results"):
        fronts = load_fronts(tmp_path, ["expt2_benchmark", "expt5_arbitrary"])
    assert list(fronts) == ["expt5_arbitrary"]
    assert "is the front of expt5_arbitrary, not of expt2_benchmark" in caplog.text


def test_a_front_on_disk_that_cannot_be_read_is_named_so_not_absent(tmp_path):
    """A truncated frontier.json read "no frontier run" in the headline, "frontier.json missing" in
    the Findings and the same in the study, as if never run."""
    import json

    from valve_torchrl.analysis.findings import expt2_front, expt5_front
    from valve_torchrl.analysis.study import _front_summary
    from valve_torchrl.reporting.results import load_fronts

    for folder in ("expt2_benchmark", "expt5_arbitrary"):
        (tmp_path / folder).mkdir()
    bad = tmp_path / "expt2_benchmark" / "frontier.json"
    bad.write_text(json.dumps(frontier_doc())[:25])
    fronts = load_fronts(tmp_path, ["expt2_benchmark", "expt5_arbitrary"])  # expt5: no file at all
    assert list(fronts) == [] and fronts.problems == {
        "expt2_benchmark": f"{bad} present but unreadable (truncated or malformed JSON)"}
    rl = {"iae": 100.0, "valve_travel": 50.0}
    rows = {r["experiment"]: r for r in FC.headline({"expt2_benchmark": {"ddpg": rl}, "expt5_arbitrary": {"ddpg": rl}},
                                                  fronts, ["expt2_benchmark", "expt5_arbitrary"])}
    assert rows["expt2_benchmark"]["rl_front"]["status"] == f"{bad} present but unreadable (truncated or malformed JSON)"
    assert rows["expt5_arbitrary"]["rl_front"]["status"] == "no frontier run"
    m = {"ddpg": rl, "pid": {"iae": 200.0, "valve_travel": 40.0}}
    assert f"{bad} present but unreadable" in expt2_front(m, None, fronts.problems["expt2_benchmark"]).evidence
    assert "frontier/expt5_arbitrary/frontier.json missing" in expt5_front(m, None).evidence
    summary = _front_summary({"clipped": fronts}, {}, ["expt2_benchmark", "expt5_arbitrary"])["clipped"]
    assert summary["expt2_benchmark"]["status"].endswith("present but unreadable (truncated or malformed JSON)")
    assert summary["expt5_arbitrary"]["status"] == "no frontier run"
