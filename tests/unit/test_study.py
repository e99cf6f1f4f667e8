"""Studies (issues 14 and 15): arms, medians, fronts and verdicts of a small fake study on disk.

Nothing trains or evaluates here: the study's files are written by hand, with metrics chosen so
that every expected number is computed in the test by hand (medians of three values, the front's
IAE read linearly in log10(travel), the valve travel of a hand-made trace), never by the code
under test.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from valve_torchrl.analysis import study as S
from valve_torchrl.reporting import results as L
from valve_torchrl.reporting.study import render_markdown, write_study_aggregate

EXPTS = S.EXPERIMENTS
VALVE = {"clipped": {"clip": True, "boundary": "stick"}, "unclipped": {"clip": False, "boundary": "zero"}}
PID = {"expt1_constant": {"iae": 13000.0, "valve_travel": 55.0, "overshoot_pct": 17.0, "settling_time_s": 600.0,
                          "settled": True},
       "expt2_benchmark": {"iae": 35000.0, "valve_travel": 120.0},
       "expt5_arbitrary": {"iae": 26000.0, "valve_travel": 86.0}}
# The front of Expt-2 and Expt-5: members at travel 10, 100, 1000 with IAE 100, 50, 25.
FRONT = ((10.0, 100.0), (100.0, 50.0), (1000.0, 25.0))


def front_iae(travel: float) -> float:
    """The hand-made front's IAE at `travel`: linear in log10(travel), held past 1000."""
    if travel >= 1000.0:
        return 25.0
    lo, hi = (FRONT[0], FRONT[1]) if travel <= 100.0 else (FRONT[1], FRONT[2])
    f = (math.log10(travel) - math.log10(lo[0])) / (math.log10(hi[0]) - math.log10(lo[0]))
    return lo[1] + f * (hi[1] - lo[1])


def write_trace(d: Path, *, tail_moves=(), y_max=101.0):
    """A 2000 s trace at 1 s: the valve at 20 % but for `tail_moves` (t, new position) steps."""
    t = np.arange(0.0, 2001.0)
    x = np.full_like(t, 20.0)
    for when, pos in tail_moves:
        x[t >= when] = pos
    y = np.full_like(t, 100.0)
    y[5] = y_max
    rows = ["t,reference,y,error,u,x,y_true,reference_seen,controller"]
    rows += [f"{a},100,{b},{100 - b},{c},{c},{b},100,ddpg" for a, b, c in zip(t, y, x, strict=True)]
    (d / "trace.csv").write_text("\n".join(rows) + "\n")


def write_job(root: Path, sweep: str, num: int, overrides: list[str], config: dict, seed: int, *, policy=True):
    """One finished training job of a study, as Hydra and the train app leave it."""
    words = "+".join(o.replace("=", ":") for o in [*overrides, f"seed={seed}"])
    d = root / "train" / sweep / f"{num}_{words}"
    (d / ".hydra").mkdir(parents=True)
    cfg = {"seed": seed, "resume": True, "threads": 1, "train": {"progress": False, "episodes": None},
           "valve": {"clip": True, "boundary": "stick", "fS": 8.4}, "reward": {"max_flow": 200.0, "min_flow": 0.0},
           "curriculum": {"name": "graded", "budget_scale": 0.2}, "reading": "paper_text", "obs": {"name": "paper"}}
    for key, value in config.items():
        head, _, leaf = key.rpartition(".")
        node = cfg
        for part in filter(None, head.split(".")):
            node = node.setdefault(part, {})
        node[leaf] = value
    (d / ".hydra" / "config.yaml").write_text(yaml.safe_dump(cfg))
    ov = [*overrides, f"seed={seed}", f"sweep={sweep}", "curriculum.budget_scale=0.2", "resume=True", "threads=1",
          "train.progress=False"]
    (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(ov))
    (d / "training.json").write_text(json.dumps({"curriculum": "graded", "seed": seed, "stages": [],
                                                 "wall_s": 100.0 + 10 * seed}))
    if policy:
        (d / "policy.pt").write_bytes(b"x")
    return d


def write_eval(root: Path, job: Path, valve: str, metrics: dict[str, dict], traces: dict[str, dict] | None = None):
    rel = job.relative_to(root / "train")
    for expt in EXPTS:
        d = root / "eval" / rel / valve / expt
        d.mkdir(parents=True)
        (d / "metrics.json").write_text(json.dumps({"ddpg": metrics[expt]}))
        write_trace(d, **(traces or {}).get(expt, {}))


def write_pid_and_front(root: Path, valve: str, *, front=True):
    for expt in EXPTS:
        d = root / "eval" / "pid" / valve / expt
        d.mkdir(parents=True)
        (d / "metrics.json").write_text(json.dumps({"pid": PID[expt]}))
        if front and expt != "expt1_constant":
            f = root / "frontier" / valve / expt
            f.mkdir(parents=True)
            pts = [{"iae": c, "valve_travel": w} for w, c in FRONT] + [{"iae": 200.0, "valve_travel": 50.0}]
            (f / "frontier.json").write_text(json.dumps({"experiment": expt, "points": pts, "front_travel": [0, 1, 2],
                                                         "named": {"pid": PID[expt]}}))


def metrics(iae_track: float, travel_track: float, *, overshoot: float, settling: float, settled: bool = True):
    return {"expt1_constant": {"iae": 6000.0, "valve_travel": 300.0, "valve_reversals": 4.0,
                               "overshoot_pct": overshoot, "settling_time_s": settling, "settled": settled},
            "expt2_benchmark": {"iae": iae_track, "valve_travel": travel_track, "valve_reversals": 9.0},
            "expt5_arbitrary": {"iae": iae_track, "valve_travel": travel_track, "valve_reversals": 9.0}}


@pytest.fixture
def study(tmp_path):
    """Arm A (3 seeds, gentle, beyond the front), arm B (2 seeds, bang-bang), arm C (the author's valve).

    Arm A, seeds 0-2: Expt-2/5 IAE 30, 35, 45 at travel 100 (the front's IAE there is 50: ratios
    0.6, 0.7, 0.9); Expt-1 overshoot 1, 2, 8 %; settling 200, 250 s and never (2000 s); valve
    travel over the last 500 s 0, 3 (one move 20 -> 23 at t = 1800) and 10 (20 -> 25 -> 20).
    Seed 2 is a confirmation job of another sweep whose config is arm A's.
    """
    root = tmp_path / "study"
    a = [write_job(root, "wear_obs", i, ["obs=valve_position"], {"obs.name": "valve_position"}, i) for i in (0, 1)]
    a.append(write_job(root, "wear_confirm", 0, ["recipe=wear_aware"], {"obs.name": "valve_position"}, 2))
    a_metrics = [metrics(30.0, 100.0, overshoot=1.0, settling=200.0), metrics(35.0, 100.0, overshoot=2.0, settling=250.0),
                 metrics(45.0, 100.0, overshoot=8.0, settling=2000.0, settled=False)]
    a_tails = [{}, {"tail_moves": [(1800.0, 23.0)]}, {"tail_moves": [(1600.0, 25.0), (1700.0, 20.0)]}]
    for job, m, tail in zip(a, a_metrics, a_tails, strict=True):
        write_eval(root, job, "clipped", m, {"expt1_constant": tail})
    # Arm B: the same overrides' words in another sweep with another config: its own arm.
    b = [write_job(root, "wear_action", i, ["obs=valve_position"], {"obs.name": "valve_position",
                                                                   "action": {"name": "incremental"}}, i) for i in (0, 1)]
    write_eval(root, b[0], "clipped", metrics(60.0, 5000.0, overshoot=0.0, settling=100.0))
    write_eval(root, b[1], "clipped", metrics(60.0, 5000.0, overshoot=0.0, settling=100.0),
               {"expt2_benchmark": {"y_max": 250.0}})  # leaves max_flow 200: a termination
    # Arm C: the author's unclipped valve, evaluated on it and clipped.
    c = write_job(root, "reading_author", 0, ["reading=author_code_rounds", "curriculum=graded"],
                  {"reading": "author_code_rounds", "valve.clip": False, "valve.boundary": "zero",
                   "reward.max_flow": 120.0}, 0)
    write_eval(root, c, "unclipped", metrics(40.0, 100.0, overshoot=0.5, settling=210.0))
    write_eval(root, c, "clipped", metrics(80.0, 1000.0, overshoot=0.5, settling=210.0))
    write_job(root, "wear_obs", 9, ["obs=history"], {"obs.name": "history"}, 0, policy=False)  # unfinished: skipped
    write_pid_and_front(root, "clipped")
    write_pid_and_front(root, "unclipped", front=False)
    return root


A, B, C = "wear_obs: obs=valve_position", "wear_action: obs=valve_position", \
    "reading_author: curriculum=graded reading=author_code_rounds"


# ------------------------------------------------------------------------------ arms
def test_arms_are_the_overrides_minus_the_seed_and_the_config_decides(study):
    runs = L.find_training_runs(study / "train", arm_by="overrides")
    by_arm = {}
    for r in runs:
        by_arm.setdefault(r.arm, []).append(r.seed)
    # The confirmation job (another sweep, other words, arm A's config) joins arm A under A's name;
    # arm B reads like A but computes something else; the unfinished job is left out.
    assert by_arm == {A: [0, 1, 2], B: [0, 1], C: [0]}
    assert {r.rel for r in runs if r.arm == A} == {"wear_obs/0_obs:valve_position+seed:0",
                                                  "wear_obs/1_obs:valve_position+seed:1",
                                                  "wear_confirm/0_recipe:wear_aware+seed:2"}


def test_one_arm_at_two_budgets_is_two_arms_named_by_their_budgets(tmp_path):
    """A screen's arm and its full-budget confirmation read alike but for the budget: two arms, each
    named with its budget; two configs that differ otherwise keep the sha1 in their names."""
    write_job(tmp_path, "wear_obs", 0, ["obs=history"], {"obs.name": "history"}, 0)
    write_job(tmp_path, "wear_obs_full", 0, ["obs=history"], {"obs.name": "history", "curriculum.budget_scale": 1.0}, 0)
    write_job(tmp_path, "wear_obs_full", 1, ["obs=history"], {"obs.name": "history", "curriculum.budget_scale": 1.0}, 1)
    for d in (tmp_path / "train" / "wear_obs_full").iterdir():  # what the full-budget sweep left as its sweep
        ov = [o.replace("sweep=wear_obs_full", "sweep=wear_obs") for o in yaml.safe_load((d / ".hydra" / "overrides.yaml").read_text())]
        (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(ov))
    by_arm = {}
    for r in L.find_training_runs(tmp_path / "train", arm_by="overrides"):
        by_arm.setdefault(r.arm, []).append(r.seed)
    assert by_arm == {"wear_obs: obs=history @ budget 0.2": [0], "wear_obs: obs=history @ budget 1": [0, 1]}
    # Same budget, another config (a key the overrides do not show): the sha1 tells them apart
    write_job(tmp_path, "wear_obs_x", 0, ["obs=history"], {"obs.name": "history", "agent.tau": 0.01}, 5)
    d = next((tmp_path / "train" / "wear_obs_x").iterdir())
    ov = [o.replace("sweep=wear_obs_x", "sweep=wear_obs") for o in yaml.safe_load((d / ".hydra" / "overrides.yaml").read_text())]
    (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(ov))
    arms = {r.arm for r in L.find_training_runs(tmp_path / "train", arm_by="overrides")}
    assert len(arms) == 3 and all(re.fullmatch(r"wear_obs: obs=history \[[0-9a-f]{6}\]", a) for a in arms)


def test_a_key_newer_than_a_job_at_its_default_is_no_difference(tmp_path):
    """A job trained before ``reward.deadband`` existed (no such key in its config) and one trained
    after it at the default (0.0) are one arm; a job at another value is another arm."""
    write_job(tmp_path, "reading_ablation", 0, ["reading=author_schedule"], {"reading": "author_schedule"}, 0)
    write_job(tmp_path, "reading_ablation_s12", 0, ["reading=author_schedule"],
              {"reading": "author_schedule", "reward.deadband": 0.0}, 1)
    write_job(tmp_path, "reading_ablation_s12", 1, ["reading=author_schedule"],
              {"reading": "author_schedule", "reward.deadband": 1.0}, 2)
    for d in (tmp_path / "train" / "reading_ablation_s12").iterdir():  # the second run's sweep was the same file
        ov = [o.replace("sweep=reading_ablation_s12", "sweep=reading_ablation")
              for o in yaml.safe_load((d / ".hydra" / "overrides.yaml").read_text())]
        (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(ov))
    runs = L.find_training_runs(tmp_path / "train", arm_by="overrides")
    keys = {r.seed: r.key for r in runs}
    assert keys[0] == keys[1] != keys[2]
    by_arm = {}
    for r in runs:
        by_arm.setdefault(r.arm, []).append(r.seed)
    assert sorted(by_arm.values()) == [[0, 1], [2]]


def test_the_seeds_study_keeps_its_arms(tmp_path):
    """Without arm_by, arms stay training.json's curriculum (the seeds study's graded/direct)."""
    d = write_job(tmp_path, "s", 0, ["curriculum=direct"], {}, 3)
    (d / "training.json").write_text(json.dumps({"curriculum": "direct", "seed": 3, "stages": []}))
    (r,) = L.find_training_runs(tmp_path / "train")
    assert (r.arm, r.seed, r.name) == ("direct", 3, "direct_s3")
    (r,) = L.find_training_runs(tmp_path / "train", arm_by="overrides")
    assert r.arm == "s: curriculum=direct"


def test_trace_facts_count_the_last_500_s_by_hand():
    t = np.arange(0.0, 2001.0)
    x = np.where(t >= 1600, 25.0, 20.0)
    x = np.where(t >= 1700, 20.0, x)
    x[t == 1400] = 30.0  # a move before the window (20 -> 30 -> 20) does not count
    facts = S.trace_facts({"t": t, "x": x, "u": x, "y": np.linspace(-1.0, 130.0, t.size)})
    assert facts["tail_travel"] == pytest.approx(10.0)
    assert (facts["y_min"], facts["y_max"]) == (-1.0, 130.0)


# ------------------------------------------------------------------------ aggregate
def test_medians_fronts_and_the_goal_by_hand(study):
    # Seed 2 was killed and resumed: its last process took 3 s, its stages 125 s in all (the time read)
    (record,) = study.glob("train/wear_confirm/*seed:2/training.json")
    record.write_text(json.dumps({**json.loads(record.read_text()), "wall_s": 3.0, "stage_wall_s": 125.0}))
    agg = S.study_aggregate(L.load_study(study))
    assert list(agg["arms"]) == sorted([A, B, C])
    a = agg["arms"][A]
    assert a["seeds"] == [0, 1, 2] and a["own_valve"] == "clipped" and list(a["valves"]) == ["clipped"]
    assert a["train_wall_s"]["values"] == [100.0, 110.0, 125.0]
    e2 = a["valves"]["clipped"]["experiments"]["expt2_benchmark"]
    assert e2["metrics"]["iae"]["median"] == 35.0 and e2["metrics"]["iae"]["q25"] == 32.5
    assert e2["front"]["iae_ratio"]["values"] == pytest.approx([30 / 50, 35 / 50, 45 / 50])
    assert e2["front"]["beyond"] == {"count": 3, "n": 3}
    e1 = a["valves"]["clipped"]["experiments"]["expt1_constant"]
    assert e1["metrics"]["tail_travel"]["values"] == pytest.approx([0.0, 3.0, 10.0])
    assert e1["settled"] == {"count": 2, "n": 3}
    goal = a["valves"]["clipped"]["goal"]
    parts = {p["key"]: p for p in goal["parts"]}
    assert parts["expt2_front"]["median"] == pytest.approx(0.7) and parts["expt2_front"]["met"]
    assert parts["expt2_front"]["seeds_met"] == 2  # 0.6 and 0.7 <= 0.8; 0.9 is not
    assert parts["expt1_settling"]["median"] == 250.0 and parts["expt1_settling"]["seeds_met"] == 2
    assert parts["expt1_overshoot"]["median"] == 2.0 and parts["expt1_rest"]["median"] == pytest.approx(3.0)
    assert parts["no_termination"]["met"] and parts["no_termination"]["seeds_met"] == 3
    assert goal["met"] is True and goal["seeds_all"] == 2  # seeds 0 and 1
    picture = a["valves"]["clipped"]["picture"]
    assert picture["met"] is False and picture["seeds_all"] == 1  # median settling 250 > 220; seed 0 meets it all


def test_a_bang_bang_arm_fails_and_a_termination_is_counted(study):
    agg = S.study_aggregate(L.load_study(study))
    b = agg["arms"][B]["valves"]["clipped"]
    assert b["experiments"]["expt2_benchmark"]["front"]["iae_ratio"]["median"] == pytest.approx(60.0 / front_iae(5000.0))
    assert b["experiments"]["expt2_benchmark"]["front"]["beyond"] == {"count": 0, "n": 2}
    assert b["terminations"] == {"count": 1, "n": 2, "names": ["wear_action/1_obs:valve_position+seed:1"]}
    parts = {p["key"]: p for p in b["goal"]["parts"]}
    assert not parts["expt2_travel"]["met"] and not parts["no_termination"]["met"]
    assert b["goal"]["met"] is False and b["goal"]["seeds_all"] == 0
    # the part's "median" is the count of terminated seeds: said so (it read "no_termination 1 ✗ 1/2")
    assert "no_termination 1 terminated \u2717 1/2" in render_markdown(agg)
    # The ranking rule: the mean of the Expt-2 and Expt-5 median IAE ratios, own valve, lower first.
    assert [r["arm"] for r in agg["ranking"]][:2] == [A, B] or agg["ranking"][0]["arm"] == A
    assert agg["ranking"][0]["score"] == pytest.approx(0.7)


def test_the_authors_valve_is_reported_both_ways(study):
    agg = S.study_aggregate(L.load_study(study))
    c = agg["arms"][C]
    assert c["own_valve"] == "unclipped" and list(c["valves"]) == ["unclipped", "clipped"]
    # No front on the unclipped valve: the front parts cannot be judged, the goal is not judged.
    un = c["valves"]["unclipped"]
    assert un["experiments"]["expt2_benchmark"]["front"]["not_placed"][0]["reason"] == "no frontier run"
    assert un["goal"]["met"] is None
    assert un["picture"]["met"] is True  # settling 210 <= 220, overshoot 0.5, tail 0
    # Clipped, at travel 1000 the front's IAE is 25: ratio 80 / 25.
    cl = c["valves"]["clipped"]["experiments"]["expt2_benchmark"]["front"]
    assert cl["iae_ratio"]["median"] == pytest.approx(80.0 / 25.0)
    assert c["stop_range"] if "stop_range" in c else True
    assert agg["fronts"]["unclipped"]["expt2_benchmark"]["status"] == "no frontier run"


def test_written_aggregate_tables_and_figure(study):
    paths = write_study_aggregate(study)
    agg = json.loads(paths["json"].read_text())
    assert agg["arms"][A]["valves"]["clipped"]["goal"]["met"] is True
    md = paths["md"].read_text()
    assert md == render_markdown(agg, paths["md"].parent)  # the Markdown is a function of the JSON
    assert f"| 1 | `{A}` | 3 | 35 [32.5, 40] |" in md
    assert "**met** (2/3 seeds meet all)" in md
    assert "not judged" in md  # arm C on its unclipped valve
    assert [p.name for p in paths["figures"]] == ["fronts_clipped.png", "fronts_unclipped.png"]
    assert all(p.stat().st_size > 10_000 for p in paths["figures"])
    assert "![every seed of every arm on the clipped valve's PI front](fronts_clipped.png)" in md


# --------------------------------------------------------------------- bad inputs
def test_no_runs_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"no training.json with a policy.pt under .*nothing/train"):
        write_study_aggregate(tmp_path / "nothing")
    assert not (tmp_path / "nothing" / "aggregate").exists()


def test_an_arm_with_a_missing_evaluation_is_a_clear_error(study):
    gone = study / "eval" / "wear_action" / "0_obs:valve_position+seed:0" / "clipped" / "expt5_arbitrary" / "metrics.json"
    gone.unlink()
    with pytest.raises(FileNotFoundError, match=re.escape(f"{gone}: no such evaluation") + ".*make study-"):
        write_study_aggregate(study)
    assert not (study / "aggregate").exists()  # nothing written


def test_an_unreadable_evaluation_is_named_so_and_listed_as_lacking(study):
    """A truncated metrics.json used to read "no such evaluation" while the study's evaluation step
    (``study_evaluations``, which only checked that the file exists) never ran it again."""
    rel = "wear_action/0_obs:valve_position+seed:0"
    bad = study / "eval" / rel / "clipped" / "expt5_arbitrary" / "metrics.json"
    bad.write_text(bad.read_text()[:20])
    with pytest.raises(ValueError, match=re.escape(f"{bad}: present but unreadable") + ".*evaluates that run again"):
        write_study_aggregate(study)
    assert not (study / "aggregate").exists()  # nothing written
    assert [str(d.relative_to(study)) for d, _ in L.study_evaluations(study)] == [f"eval/{rel}/clipped"]


def test_a_missing_clipped_evaluation_of_the_authors_valve_is_an_error(study):
    d = study / "eval" / "reading_author" / "0_reading:author_code_rounds+curriculum:graded+seed:0" / "clipped"
    (d / "expt1_constant" / "trace.csv").unlink()
    with pytest.raises(FileNotFoundError, match=r"expt1_constant/trace.csv: no such trace"):
        L.load_study(study)


def test_an_unknown_valve_model_is_refused_naming_the_config(tmp_path):
    write_job(tmp_path, "s", 0, ["valve.clip=false"], {"valve.clip": False}, 0)  # clip false, boundary stick
    with pytest.raises(ValueError, match=r"config.yaml: valve.clip=False valve.boundary=stick: not a valve model"):
        L.load_study(tmp_path)


# ------------------------------------------------------------------ the Makefile's lists
def test_the_evaluations_a_study_lacks(study):
    rel = "reading_author/0_reading:author_code_rounds+curriculum:graded+seed:0"
    for valve in ("unclipped", "clipped"):
        for expt in EXPTS:
            (study / "eval" / rel / valve / expt / "metrics.json").unlink()
    todo = {str(d.relative_to(study)): o for d, o in L.study_evaluations(study)}
    assert set(todo) == {f"eval/{rel}/unclipped", f"eval/{rel}/clipped"}
    assert todo[f"eval/{rel}/unclipped"].endswith("reading=author_code_rounds valve.clip=false valve.boundary=zero")
    assert todo[f"eval/{rel}/clipped"].endswith("reading=paper_text valve.clip=true valve.boundary=stick")
    assert todo[f"eval/{rel}/clipped"].startswith("controllers=[ddpg] policy=")


def test_study_valves_and_front_reuse_check(study, capsys):
    assert L.main(["study-valves", str(study)]) == 0
    assert capsys.readouterr().out.splitlines() == ["clipped\tvalve.clip=true valve.boundary=stick",
                                                    "unclipped\tvalve.clip=false valve.boundary=zero"]
    front = study / "frontier" / "clipped" / "expt2_benchmark" / "frontier.json"
    pid = study / "eval" / "pid" / "clipped" / "expt2_benchmark" / "metrics.json"
    assert L.main(["front-matches", str(front), str(pid)]) == 0
    other = study / "eval" / "pid" / "clipped" / "expt5_arbitrary" / "metrics.json"  # another experiment's PID
    assert L.main(["front-matches", str(front), str(other)]) == 1
    assert "not reused" in capsys.readouterr().err


def test_findings_rows_of_the_studies(study):
    agg = S.study_aggregate(L.load_study(study))
    reference = {"expt1_constant": {"ddpg": {"settling_time_s": 1997.7, "overshoot_pct": 5.7}}}
    (row,) = S.study_findings({"study-reading": agg}, reference)
    # Arm C (the author's MDP) meets the picture on its own, unclipped valve: settling 210 s, overshoot 0.5 %.
    assert (row.key, row.verdict) == ("author_expt1_picture", "reproduced")
    assert f"`{C}` (unclipped, 1 seeds, budget 0.2): reproduced, 1/1 seeds" in row.evidence
    assert "paper_text (the report's DDPG): settling_time_s 1998, overshoot_pct 5.7" in row.evidence
    # The whole author_code reading (the schedule included) is the author's MDP too, not a single
    # item; an author_* reading of one item is listed with the seeds that meet the picture.
    whole, single = "reading_author_code_full: curriculum=graded reading=author_code", "ablation: reading=author_valve"
    both = {**agg, "arms": {**agg["arms"], whole: {**agg["arms"][C], "reading": "author_code"},
                            single: {**agg["arms"][C], "reading": "author_valve"},
                            "other: obs=paper": {**agg["arms"][A], "reading": None}}}
    (row,) = S.study_findings({"study-reading": both}, reference)
    assert f"`{whole}` (unclipped, 1 seeds, budget 0.2): reproduced, 1/1 seeds" in row.evidence
    assert f"single items, seeds meeting the picture: `{single}` 1/1;" in row.evidence
    wear = {**agg, "arms": {k: v for k, v in agg["arms"].items() if k != C},
            "ranking": [r for r in agg["ranking"] if r["arm"] != C]}
    (row,) = S.study_findings({"study-wear": wear})
    assert (row.key, row.verdict) == ("wear_goal", "reproduced")
    assert row.evidence.startswith(f"best-ranked arm `{A}` (3 seeds, budget 0.2): 2/3 seeds meet all")


def _unplaced_arm(root: Path, travels_ratios: list[tuple[float, float]]):
    """Arm D: one seed per ``(Expt-2/5 travel, IAE)``; a travel of 5 lies below the front's gentlest
    member (10 %), where the front has no IAE to compare with."""
    for i, (travel, iae) in enumerate(travels_ratios):
        job = write_job(root, "wear_caps", i, ["agent.caps.lambda_t=10"], {"agent.caps.lambda_t": 10}, i)
        write_eval(root, job, "clipped", metrics(iae, travel, overshoot=1.0, settling=200.0))
    return "wear_caps: agent.caps.lambda_t=10"


def test_a_seed_the_front_cannot_place_fails_its_front_part(study):
    # Seed 0 at travel 100, IAE 35 (the front's 50 there: ratio 0.7); seeds 1 and 2 at 5 %, unplaced.
    arm = _unplaced_arm(study, [(100.0, 35.0), (5.0, 40.0), (5.0, 40.0)])
    agg = S.study_aggregate(L.load_study(study))
    parts = {p["key"]: p for p in agg["arms"][arm]["valves"]["clipped"]["goal"]["parts"]}
    front = parts["expt2_front"]
    assert front["median"] == pytest.approx(0.7) and front["n_known"] == 1 and front["n"] == 3
    # the verdict's median over all three, the unplaced failing: median(0.7, inf, inf) = inf > 0.8
    assert front["met"] is False and front["seeds_met"] == 1
    assert agg["arms"][arm]["valves"]["clipped"]["goal"]["met"] is False
    assert "(median of the 1 with a value)" in render_markdown(agg)


def test_one_unplaced_seed_of_three_leaves_the_median_of_all_three(study):
    # ratios 0.6 and 0.7, one unplaced: median(0.6, 0.7, inf) = 0.7 <= 0.8, met on two seeds of three
    arm = _unplaced_arm(study, [(100.0, 30.0), (100.0, 35.0), (5.0, 40.0)])
    agg = S.study_aggregate(L.load_study(study))
    parts = {p["key"]: p for p in agg["arms"][arm]["valves"]["clipped"]["goal"]["parts"]}
    assert parts["expt2_front"]["met"] is True and parts["expt2_front"]["seeds_met"] == 2
    assert parts["expt2_front"]["median"] == pytest.approx(0.65)  # the two with a value, as reported


def test_the_ranking_counts_an_unplaced_seed_as_the_verdict_does(study):
    """A: 1 of 3 seeds placed, at 0.5; B: 3 of 3 at 0.9. By the placed seeds alone A ranked first."""
    few = _unplaced_arm(study, [(100.0, 25.0), (5.0, 40.0), (5.0, 40.0)])
    for i in range(3):
        job = write_job(study, "wear_reward", i, ["reward.travel_weight=0.3"], {"reward.travel_weight": 0.3}, i)
        write_eval(study, job, "clipped", metrics(45.0, 100.0, overshoot=1.0, settling=200.0))
    all_placed = "wear_reward: reward.travel_weight=0.3"
    ranking = {r["arm"]: r for r in S.study_aggregate(L.load_study(study))["ranking"]}
    assert ranking[all_placed]["score"] == pytest.approx(0.9)
    assert ranking[few]["score"] is None  # its median seed is unplaced: not ranked
    order = [r["arm"] for r in S.study_aggregate(L.load_study(study))["ranking"]]
    assert order.index(all_placed) < order.index(few)


def test_a_nan_trace_value_fails_its_seed_not_the_part(study):
    """Arm A's tail travels are 0, 3 and 10 (median 3 <= 5: met). A NaN one (a trace of a flow that
    diverged) used to make the part's median NaN, failing it whatever the other seeds did."""
    loaded = L.load_study(study)
    runs = [r for r in loaded["runs"] if r["evals"].get("clipped") and
            r["evals"]["clipped"]["expt1_constant"].get("tail_travel") == 10.0]
    assert len(runs) == 1
    runs[0]["evals"]["clipped"]["expt1_constant"]["tail_travel"] = math.nan
    agg = S.study_aggregate(loaded)
    rest = {p["key"]: p for p in agg["arms"][A]["valves"]["clipped"]["goal"]["parts"]}["expt1_rest"]
    assert rest["n_known"] == 2 and rest["median"] == pytest.approx(1.5)  # 0 and 3, as reported
    assert rest["met"] is True and rest["seeds_met"] == 2  # median(0, 3, inf) = 3 <= 5
    # The tables: the median of the other two (0, 3: 1.5), marked as over 2 of the 3 seeds. The NaN
    # used to blank the cell (n/a [n/a, n/a]) while the verdict quoted a median
    tail = agg["arms"][A]["valves"]["clipped"]["experiments"]["expt1_constant"]["metrics"]["tail_travel"]
    assert (tail["n"], tail["median"], tail["q25"], tail["q75"]) == (2, 1.5, 0.75, 2.25)
    md = render_markdown(agg)
    assert "1.5 [0.75, 2.25] (2/3)" in md and "n/a [n/a, n/a]" not in md


def test_a_diverged_iae_counts_as_failing_in_the_ranking(study):
    """Ratios 0.6, 0.7 and a NaN IAE (a diverged flow; the front still places its travel): the
    ranking's median over all three counts it failing, median(0.6, 0.7, inf) = 0.7, not the two
    others' 0.65 (and not NaN, which left the arm unranked)."""
    arm = _unplaced_arm(study, [(100.0, 30.0), (100.0, 35.0), (100.0, math.nan)])
    agg = S.study_aggregate(L.load_study(study))
    ranking = {r["arm"]: r for r in agg["ranking"]}
    assert ranking[arm]["score"] == pytest.approx(0.7)
    ratio = agg["arms"][arm]["valves"]["clipped"]["experiments"]["expt2_benchmark"]["front"]["iae_ratio"]
    assert ratio["n"] == 2 and ratio["median"] == pytest.approx(0.65)
    assert "0.65 (2/3)" in render_markdown(agg)


def test_a_front_part_with_no_seed_placed_is_not_met_and_with_no_front_not_judged(study):
    arm = _unplaced_arm(study, [(5.0, 40.0), (5.0, 40.0), (5.0, 40.0)])  # every seed below the front's gentlest
    agg = S.study_aggregate(L.load_study(study))
    parts = {p["key"]: p for p in agg["arms"][arm]["valves"]["clipped"]["goal"]["parts"]}
    assert parts["expt2_front"]["n_known"] == 0 and parts["expt2_front"]["met"] is False  # was None ("?")
    # arm C on the unclipped valve, which has no front: its front parts stay not judged
    c = {p["key"]: p for p in agg["arms"][C]["valves"]["unclipped"]["goal"]["parts"]}
    assert c["expt2_front"]["met"] is None


def test_a_flow_that_diverged_to_nan_is_a_termination(study):
    job = write_job(study, "wear_reward", 0, ["reward.travel_weight=0.3"], {"reward.travel_weight": 0.3}, 0)
    write_eval(study, job, "clipped", metrics(60.0, 100.0, overshoot=0.0, settling=100.0),
               {"expt5_arbitrary": {"y_max": math.nan}})
    agg = S.study_aggregate(L.load_study(study))
    arm = agg["arms"]["wear_reward: reward.travel_weight=0.3"]["valves"]["clipped"]
    assert arm["terminations"]["count"] == 1
    parts = {p["key"]: p for p in arm["goal"]["parts"]}
    assert parts["no_termination"]["met"] is False and parts["no_termination"]["seeds_met"] == 0


def test_the_makefile_evaluates_the_experiments_the_aggregate_reads():
    """``make study-eval-X STUDY_EXPERIMENTS=...`` may not evaluate other experiments than the
    aggregate reads (it would list the runs as lacking forever): the variable is fixed, and equal."""
    import shutil
    import subprocess

    if shutil.which("make") is None:
        pytest.skip("no make")
    repo = Path(__file__).resolve().parents[2]
    out = subprocess.run(["make", "-pq", "help", "STUDY_EXPERIMENTS=expt1_constant"], cwd=repo,
                         capture_output=True, text=True, timeout=60).stdout
    (line,) = [ln for ln in out.splitlines() if ln.startswith("STUDY_EXPERIMENTS ")]
    assert line.split(":=", 1)[1].strip().split(",") == list(S.EXPERIMENTS)
