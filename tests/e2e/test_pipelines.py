"""Slow end-to-end runs (``make test-all``): the quick reproduce pipeline and a seeds multirun."""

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


def test_quick_reproduce_pipeline_writes_a_complete_report(tmp_path):
    repro = tmp_path / "reproduce"
    run(["make", "reproduce-report", f"REPRO={repro}", "SCALE=0.002", f"BIN={Path(sys.executable).parent}",
         "TRAIN_ARGS=agent.compile=false env.num_envs=10"], timeout=1800)
    md = (repro / "report.md").read_text()
    for heading in ("Results beside the paper", "Graded Learning", "Stability", "Findings", "Provenance"):
        assert heading in md, heading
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
    assert '"train"' in prov and '"evaluate"' in prov


def test_joblib_multirun_of_both_arms_and_its_aggregate(tmp_path):
    seeds = tmp_path / "seeds"
    run([sys.executable, "-m", "valve_torchrl.train", "-m", "curriculum=graded,direct", "seed=0",
         "curriculum.budget_scale=0.002", "agent.compile=false", "env.num_envs=10", "train.progress=false",
         "logger=none", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "threads=1",
         f"hydra.sweep.dir={seeds / 'train'}"], timeout=1200)
    assert len(list((seeds / "train").glob("*/training.json"))) == 2
    run([sys.executable, "-m", "valve_torchrl.report", f"seeds_dir={seeds}", "reproduce_dir=null",
         'eval_overrides=["sim.duration=200"]'], timeout=1200)
    table = (seeds / "aggregate" / "aggregate.md").read_text()
    assert "graded" in table and "direct" in table
