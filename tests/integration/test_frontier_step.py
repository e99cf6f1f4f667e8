"""``make reproduce-frontier`` on a copy of the report fixture (tests/fixtures/reproduce).

The pipeline's frontier step runs the frontier app on the experiments of the report's headline
that lack a ``frontier.json``, with the trained policy overlaid, skips the others (and itself once
done), and refuses an experiment whose frontier predates the policy, changing nothing. make is
called with this interpreter's ``BIN`` and a fresh ``STAMP``, so it never reinstalls the package.
"""

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from valve_torchrl.reporting.report import build_report

ROOT = Path(__file__).resolve().parents[2]
FIXTURE = ROOT / "tests" / "fixtures" / "reproduce"
# A 2 x 2 PI grid whose front spans the fixture policy's Expt-5 valve travel (64 %): from 25 % up.
TINY = "FRONTIER_ARGS=frontier.grid.Kp=[0.05,1.5] frontier.grid.Ki=[0.001,0.01] frontier.simc_tau_c=[20.0] " \
       "frontier.named=[pid]"




def make(tmp_path, *args):
    stamp = tmp_path / "venv-installed"
    stamp.touch()  # newer than pyproject.toml: make sees the venv as installed
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(["make", f"BIN={Path(sys.executable).parent}", f"STAMP={stamp}", *args], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=600)


def snapshot(folder: Path) -> dict[Path, tuple[bytes, int]]:
    return {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(folder.rglob("*")) if p.is_file()}


def test_frontier_step_runs_what_is_missing_skips_the_rest_and_refuses_a_newer_policy(tmp_path, scripted_policy):
    repro = tmp_path / "reproduce"
    shutil.copytree(FIXTURE, repro)
    policy = repro / "train" / "policy.pt"
    scripted_policy(policy)
    hour_ago = time.time() - 3600
    os.utime(policy, (hour_ago, hour_ago))  # trained before the fixture's results ...
    for p in (repro / "frontier").rglob("*"):  # ... which are now, whenever the checkout was made
        os.utime(p)
    for done in ("eval", "stability"):
        (repro / done / ".done").touch()
    shutil.rmtree(repro / "frontier" / "expt5_arbitrary")
    kept = snapshot(repro / "frontier")

    res = make(tmp_path, "reproduce-frontier", f"REPRO={repro}", TINY)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    # Expt-5 ran, alone, with the policy overlaid; Expt-1 and 2 were left byte for byte.
    assert "#0 : experiment=expt5_arbitrary" in res.stdout + res.stderr
    assert "experiment=expt1_constant" not in res.stdout + res.stderr
    doc = json.loads((repro / "frontier" / "expt5_arbitrary" / "frontier.json").read_text())
    assert doc["experiment"] == "expt5_arbitrary" and doc["n_members"] == 4
    assert doc["named"]["policy_0"]["path"] == str(policy) and set(doc["named"]) == {"pid", "simc", "policy_0"}
    assert (repro / "frontier" / "expt5_arbitrary" / "frontier.png").is_file()
    assert {p: v for p, v in snapshot(repro / "frontier").items() if p in kept} == kept
    assert (repro / "frontier" / ".done").is_file()
    assert "frontier" in json.loads((repro / "provenance.json").read_text())["steps"]
    # The report's headline (the report step, here in-process) reads the new front: the front's
    # IAE at RL's travel, interpolated here in log10(travel).
    build_report(repro)
    rl = json.loads((repro / "eval" / "expt5_arbitrary" / "metrics.json").read_text())["ddpg"]
    front = [doc["points"][i] for i in doc["front_travel"]]
    lw = [math.log10(p["valve_travel"]) for p in front]
    x = math.log10(rl["valve_travel"])
    k = max(i for i in range(len(lw)) if lw[i] <= x)  # the front member just below RL's travel
    want = front[k]["iae"] + (front[k + 1]["iae"] - front[k]["iae"]) * (x - lw[k]) / (lw[k + 1] - lw[k])
    row = next(ln for ln in (repro / "report.md").read_text().splitlines()
               if ln.startswith("| Expt-5 | pi grid, 4 members"))
    assert float(row.split("|")[3]) == pytest.approx(want, rel=1e-3)

    # Again: the step is done, nothing runs and nothing changes.
    before = snapshot(repro / "frontier")
    again = make(tmp_path, "reproduce-frontier", f"REPRO={repro}", TINY)
    assert again.returncode == 0 and "valve_torchrl.frontier" not in again.stdout
    assert snapshot(repro / "frontier") == before

    # A retrained policy (newer than the fronts): refused, naming the file, and nothing is touched.
    os.utime(policy, None)
    refused = make(tmp_path, "reproduce-frontier", f"REPRO={repro}", TINY)
    assert refused.returncode != 0
    assert "frontier/expt1_constant/frontier.json predates" in refused.stderr and "move" in refused.stderr
    assert snapshot(repro / "frontier") == before

