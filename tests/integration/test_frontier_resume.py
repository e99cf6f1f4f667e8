"""A frontier run killed at any point, then ``make reproduce-frontier`` again: it continues.

``frontier.json`` is written last (by a rename), so an experiment without it is unfinished; the
make step clears the partial files of such an experiment (the app refuses a directory that holds
results) and runs it again. The kill is the state it leaves: the figure interrupted, then files
left as a kill during the figure would leave them.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from valve_torchrl.frontier_evaluation import run_frontier

ROOT = Path(__file__).resolve().parents[2]
FIXTURE = ROOT / "tests" / "fixtures" / "reproduce"
TINY = ["frontier.grid.Kp=[0.05,1.5]", "frontier.grid.Ki=[0.001,0.01]", "frontier.simc_tau_c=[20.0]",
        "frontier.named=[pid]"]


class Interrupt(Exception):
    pass




def test_a_frontier_killed_while_drawing_leaves_no_frontier_json(app_cfg, tmp_path, monkeypatch):
    import valve_torchrl.reporting.frontier_figure as figure

    def killed(*a, **k):
        raise Interrupt

    monkeypatch.setattr(figure, "plot_frontier", killed)
    with pytest.raises(Interrupt):
        run_frontier(app_cfg("frontier", ["experiment=expt2_benchmark", "sim.duration=100", *TINY]), tmp_path)
    assert (tmp_path / "frontier.csv").is_file() and not (tmp_path / "frontier.json").exists()


def test_make_reproduce_frontier_continues_a_killed_experiment(tmp_path, scripted_policy):
    repro = tmp_path / "reproduce"
    shutil.copytree(FIXTURE, repro)
    policy = repro / "train" / "policy.pt"
    scripted_policy(policy)
    os.utime(policy, (0, 0))  # trained before the fixture's results
    for done in ("eval", "stability"):
        (repro / done / ".done").touch()
    expt5 = repro / "frontier" / "expt5_arbitrary"
    (expt5 / "frontier.json").unlink()  # killed while its figure was being written
    png = (expt5 / "frontier.png").read_bytes()
    (expt5 / "frontier.png").write_bytes(png[: len(png) // 2])

    stamp = tmp_path / "venv-installed"
    stamp.touch()  # newer than pyproject.toml: make sees the venv as installed (never reinstalls)
    res = subprocess.run(["make", "reproduce-frontier", f"BIN={Path(sys.executable).parent}", f"STAMP={stamp}",
                          f"REPRO={repro}", "FRONTIER_ARGS=" + " ".join(TINY)], cwd=ROOT,
                         env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "#0 : experiment=expt5_arbitrary" in res.stdout + res.stderr
    assert (expt5 / "frontier.json").is_file() and (expt5 / "frontier.csv").is_file()
    assert (expt5 / "frontier.png").read_bytes().endswith(b"IEND\xaeB`\x82")  # drawn whole again
    assert not (expt5 / ".frontier.partial.json").exists() and (repro / "frontier" / ".done").is_file()
