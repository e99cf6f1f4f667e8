"""The frontier figure's policy overlay: a seeds study's policies marked per arm (issue 13)."""

import json

from valve_torchrl.frontier_evaluation import _policy_meta
from valve_torchrl.reporting.frontier_figure import (
    ARM_COLORS,
    POLICY_MARKERS,
    plot_frontier,
    policy_styles,
)


def test_policies_of_one_arm_share_a_marker_and_one_legend_entry():
    pols = [{"arm": "graded", "seed": 0}, {"arm": "direct", "seed": 0}, {"arm": "graded", "seed": 1},
            {"label": "policy 3: x/policy.pt"}, {"arm": "graded", "seed": 2}, {"label": "policy 5: y/policy.pt"}]
    styles = policy_styles(pols)
    graded = [styles[i] for i in (0, 2, 4)]
    assert {s[:2] for s in graded} == {(POLICY_MARKERS[0], ARM_COLORS[0])}
    assert [s[2] for s in graded] == ["graded (3 seeds)", None, None]  # one legend entry per arm
    assert styles[1] == (POLICY_MARKERS[1], ARM_COLORS[1], "direct")  # an arm's only policy: its own label
    assert policy_styles([{"arm": "graded", "label": "graded s0"}])[0][2] == "graded s0"
    # Policies without an arm: a marker each, after the arms', labelled alone.
    assert styles[3] == (POLICY_MARKERS[2], "tab:blue", "policy 3: x/policy.pt")
    assert styles[5] == (POLICY_MARKERS[3], "tab:blue", "policy 5: y/policy.pt")


def test_policy_meta_reads_the_training_run_beside_the_policy(tmp_path):
    run = tmp_path / "3_curriculum:direct+seed:4"
    run.mkdir()
    (run / "policy.pt").write_bytes(b"x")
    (run / "training.json").write_text(json.dumps({"curriculum": "direct", "seed": 4, "stages": []}))
    assert _policy_meta(str(run / "policy.pt"), 0) == {"label": "direct s4", "arm": "direct", "seed": 4}
    (tmp_path / "lone").mkdir()
    assert _policy_meta(str(tmp_path / "lone" / "p.pt"), 2) == {"label": "policy 2: lone/p.pt", "arm": None,
                                                                 "seed": None}
    (run / "training.json").write_text("{not json")
    assert _policy_meta(str(run / "policy.pt"), 1)["arm"] is None


def test_figure_draws_a_seeds_study(tmp_path):
    pts = [{"iae": c, "valve_travel": w, "valve_reversals": r}
           for c, w, r in ((30.0, 10.0, 1.0), (20.0, 100.0, 3.0), (10.0, 1000.0, 9.0), (0.5, 0.0, 0.0))]
    named = {"pid": {"iae": 25.0, "valve_travel": 50.0, "valve_reversals": 2.0}}
    for i, (arm, seed) in enumerate([("graded", 0), ("graded", 1), ("direct", 0)]):
        named[f"policy_{i}"] = {"arm": arm, "seed": seed, "label": f"{arm} s{seed}", "iae": 12.0 + i,
                                "valve_travel": 3000.0 + i, "valve_reversals": 100.0}
    doc = {"family": "pi", "n_members": 4, "points": pts, "front_travel": [3, 0, 1, 2], "front_reversals": [3],
           "named": named}
    (tmp_path / "frontier.json").write_text(json.dumps(doc))
    out = plot_frontier(tmp_path / "frontier.json", tmp_path / "frontier.png", title="seeds")
    assert out.stat().st_size > 10_000
