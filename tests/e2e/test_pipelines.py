"""Slow end-to-end runs (``make test-all``): the quick reproduce pipeline and the seeds pipeline.

Both call make with this interpreter's ``BIN`` and a fresh ``STAMP`` file: the venv stamp's rule
reinstalls the package whenever ``pyproject.toml`` is newer than ``.venv/.installed`` (true of a
fresh checkout), and a test must never reinstall into the shared venv.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "2"}

pytestmark = pytest.mark.slow


def run(cmd, **kw):
    res = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, **kw)
    assert res.returncode == 0, f"{cmd}\nstdout:\n{res.stdout[-3000:]}\nstderr:\n{res.stderr[-3000:]}"
    return res


def make(target, tmp_path, *args, **kw):
    stamp = tmp_path / "venv-installed"
    stamp.touch()  # newer than pyproject.toml: make sees the venv as installed
    return run(["make", target, f"BIN={Path(sys.executable).parent}", f"STAMP={stamp}", *args], **kw)


# The frontier step at a 3 x 2 PI grid (the default 32 x 32 takes about 15 s per experiment).
TINY_FRONTIER = ("FRONTIER_ARGS=frontier.grid.Kp=[0.05,0.5,5.0] frontier.grid.Ki=[0.001,0.01] "
                 "frontier.simc_tau_c=[20.0] frontier.named=[pid]")


def test_quick_reproduce_pipeline_writes_a_complete_report(tmp_path):
    repro = tmp_path / "reproduce"
    make("reproduce-report", tmp_path, f"REPRO={repro}", "SCALE=0.002",
         "TRAIN_ARGS=agent.compile=false env.num_envs=10", TINY_FRONTIER, timeout=1800)
    md = (repro / "report.md").read_text()
    for heading in ("Headline", "Results beside the paper", "Graded Learning", "Stability", "Findings",
                    "Provenance"):
        assert heading in md, heading
    # The frontier step: the headline's experiments, each with the trained policy overlaid.
    for expt in ("expt1_constant", "expt2_benchmark", "expt5_arbitrary"):
        doc = json.loads((repro / "frontier" / expt / "frontier.json").read_text())
        assert doc["n_members"] == 6 and doc["named"]["policy_0"]["path"] == str(repro / "train" / "policy.pt")
        assert doc["named"]["policy_0"]["label"] == "graded s0"
        assert f"frontier/{expt}/frontier.png" in md
    assert "### RL against the best PI at equal valve travel" in md
    assert "Expt-2: RL tracks better than the best PI at equal valve travel" in md
    for expt in ("expt1_constant", "expt1_doe", "expt2_benchmark", "expt3a_noise_reference",
                 "expt3b_noise_plant_input", "expt3c_noise_plant_output", "expt4_vibration",
                 "expt5_arbitrary", "expt6_perturbation"):
        assert expt in md, expt
    links = re.findall(r"\]\(([^)\s]+)\)", md)
    assert links
    for link in links:
        assert (repro / link).exists(), link
    html = (repro / "report.html").read_text()
    assert "data:image/png;base64," in html
    prov = (repro / "provenance.json").read_text()
    assert '"train"' in prov and '"evaluate"' in prov and '"frontier"' in prov


def test_seeds_pipeline_trains_evaluates_and_aggregates_from_disk(tmp_path):
    seeds = tmp_path / "seeds"
    args = [f"SEEDS_DIR={seeds}", "SEEDS=0", "SEEDS_EVAL_ARGS=sim.duration=200",
            "TRAIN_ARGS=curriculum.budget_scale=0.002 agent.compile=false env.num_envs=10 logger=none",
            TINY_FRONTIER]
    make("reproduce-seeds", tmp_path, *args, timeout=1800)
    assert len(list((seeds / "train").glob("*/training.json"))) == 2  # both arms, joblib
    # The evaluate multiruns: each policy and the PID on each experiment, as files on disk.
    expts = ("expt1_constant", "expt2_benchmark", "expt5_arbitrary")
    for name, ctrl in (("graded_s0", "ddpg"), ("direct_s0", "ddpg"), ("pid", "pid")):
        for expt in expts:
            doc = json.loads((seeds / "eval" / name / expt / "metrics.json").read_text())
            assert set(doc) == {ctrl}, (name, expt)
    assert (seeds / "stability" / "graded_s0" / "stability.json").is_file()
    agg = json.loads((seeds / "aggregate" / "aggregate.json").read_text())
    assert agg["experiments"] == list(expts) and agg["missing"] == []
    assert set(agg["arms"]) == {"graded", "direct"} and len(agg["stability"]) == 2
    iae = json.loads((seeds / "eval" / "graded_s0" / "expt2_benchmark" / "metrics.json").read_text())["ddpg"]["iae"]
    assert agg["arms"]["graded"]["experiments"]["expt2_benchmark"]["metrics"]["iae"]["values"] == [iae]
    table = (seeds / "aggregate" / "aggregate.md").read_text()
    assert "graded" in table and "direct" in table and "Probability of improvement" in table
    # Every seed's policy on one frontier plot per experiment, simulated as the evaluations were
    # (SEEDS_EVAL_ARGS), so that each seed is placed against the front.
    for expt in expts:
        doc = json.loads((seeds / "frontier" / expt / "frontier.json").read_text())
        assert doc["sim"]["duration"] == 200.0
        assert sorted(m["label"] for k, m in doc["named"].items() if k.startswith("policy_")) == ["direct s0",
                                                                                                "graded s0"]
        assert agg["front"]["experiments"][expt]["consistency"] == "checked"
        placed = agg["front"]["arms"]["graded"][expt]
        assert placed["beyond"]["n"] + len(placed["not_placed"]) == 1
    assert "Distance to the tracking-wear front" in table and "frontier/expt2_benchmark/frontier.png" in table
    # Again: every step finds its results and skips (nothing on disk is touched), the aggregate is rebuilt.
    results = [*(seeds / "eval").rglob("metrics.json"), *(seeds / "frontier").rglob("frontier.json")]
    stamps = {p: p.stat().st_mtime_ns for p in results}
    make("reproduce-seeds", tmp_path, *args, timeout=600)
    assert {p: p.stat().st_mtime_ns for p in results} == stamps
    # The report app alone builds the aggregate from what is on disk.
    (seeds / "aggregate" / "aggregate.json").unlink()
    run([sys.executable, "-m", "valve_torchrl.report", f"seeds_dir={seeds}", "reproduce_dir=null"], timeout=600)
    assert json.loads((seeds / "aggregate" / "aggregate.json").read_text())["arms"] == agg["arms"]


def test_study_pipeline_trains_evaluates_both_valves_and_aggregates(tmp_path):
    """``make study-reading`` on one sweep and one seed at a tiny budget: the author's unclipped valve
    is evaluated on itself and clipped, one front per valve model, and the aggregate reads it all."""
    root = tmp_path / "studies"
    args = [f"STUDY_ROOT={root}", "STUDY_SWEEPS_reading=reading_author", "STUDY_RUNS_reading=", "BUDGET=0.002",
            "STUDY_JOBS=2",  # the evaluations two at a time (study-eval-one); the training is one job
            "STUDY_EVAL_ARGS=sim.duration=200", f"FRONT_FROM={tmp_path / 'none'}",
            "TRAIN_ARGS=seed=0 agent.compile=false env.num_envs=10 logger=none", TINY_FRONTIER]
    make("study-reading", tmp_path, *args, timeout=1800)
    study = root / "study-reading"
    # Not the study's reported budget (0.2): the sweep trains beside it, into <sweep>_b<BUDGET>/
    sweep = "reading_author_b0.002"
    assert not (study / "train" / "reading_author").exists()
    jobs = sorted(p.parent.name for p in (study / "train" / sweep).glob("*/training.json"))
    assert len(jobs) == 2 and all(j.endswith("seed:0") for j in jobs)  # seed=0 wins over the sweep's 0-4
    for job in jobs:
        for valve in ("unclipped", "clipped"):
            for expt in ("expt1_constant", "expt2_benchmark", "expt5_arbitrary"):
                d = study / "eval" / sweep / job / valve / expt
                assert set(json.loads((d / "metrics.json").read_text())) == {"ddpg"} and (d / "trace.csv").is_file()
    for valve in ("clipped", "unclipped"):
        doc = json.loads((study / "frontier" / valve / "expt2_benchmark" / "frontier.json").read_text())
        assert doc["n_members"] == 6 and doc["sim"]["duration"] == 200.0
    agg = json.loads((study / "aggregate" / "aggregate.json").read_text())
    arms = {a: v["n"] for a, v in agg["arms"].items()}
    # The arm is the job's overrides minus the seed: TRAIN_ARGS are part of it (they change what it computes).
    words = "agent.compile=False curriculum={} env.num_envs=10 logger=none reading=author_code_rounds"
    assert arms == {f"reading_author: {words.format(c)}": 1 for c in ("direct", "graded")}
    for a in agg["arms"].values():
        assert a["own_valve"] == "unclipped" and list(a["valves"]) == ["unclipped", "clipped"]
    for f in agg["fronts"]["clipped"].values():
        assert f["consistency"] == "checked"
    assert (study / "aggregate" / "fronts_unclipped.png").is_file()
    prov = json.loads((study / "provenance.json").read_text())
    assert {f"train_{sweep}", "evaluate", "frontier", "aggregate"} <= set(prov["steps"])
    # Again: nothing on disk is redone.
    results = [*(study / "eval").rglob("metrics.json"), *(study / "frontier").rglob("frontier.json")]
    stamps = {p: p.stat().st_mtime_ns for p in results}
    make("study-reading", tmp_path, *args, timeout=600)
    assert {p: p.stat().st_mtime_ns for p in results} == stamps
