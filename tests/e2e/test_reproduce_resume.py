"""``make reproduce`` interrupted and run again continues (slow: it trains the quick curriculum).

The training step is killed for real (SIGKILL to make's process group while a stage trains).
The stability step's kills are the states a kill leaves, made by removing files: every result is
written whole or not at all (atomic renames), so a killed step leaves some of its files and not
the others.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "2"}
ARGS = ["SCALE=0.002", "TRAIN_ARGS=agent.compile=false env.num_envs=10 logger=none"]

pytestmark = pytest.mark.slow


def make_cmd(target, tmp_path, repro):
    stamp = tmp_path / "venv-installed"
    stamp.touch()  # newer than pyproject.toml: make sees the venv as installed (never reinstalls)
    return ["make", target, f"BIN={Path(sys.executable).parent}", f"STAMP={stamp}", f"REPRO={repro}", *ARGS]


def run(cmd, timeout=900):
    res = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, f"{cmd}\nstdout:\n{res.stdout[-3000:]}\nstderr:\n{res.stderr[-3000:]}"
    return res


def test_reproduce_train_and_stability_continue_after_a_kill(tmp_path):
    repro = tmp_path / "reproduce"
    train = repro / "train"
    proc = subprocess.Popen(make_cmd("reproduce-train", tmp_path, repro), cwd=ROOT, env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 600
    while not (train / "stages" / "03_II" / "metrics.csv").exists():  # stage 3 is training
        assert proc.poll() is None, "the training step ended before it could be killed"
        assert time.monotonic() < deadline
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (train / "policy.pt").exists() and (train / "stages" / "01_I_1" / "policy.pt").is_file()
    first = (train / "stages" / "01_I_1" / "checkpoint.pt").read_bytes()

    res = run(make_cmd("reproduce-train", tmp_path, repro))  # again: resumes, finished stages skipped
    assert "stage 01_I_1 already finished" in res.stdout + res.stderr
    assert (train / "stages" / "01_I_1" / "checkpoint.pt").read_bytes() == first
    assert (train / "policy.pt").read_bytes() == (train / "stages" / "07_VI" / "policy.pt").read_bytes()

    run(make_cmd("reproduce-stability", tmp_path, repro))
    ddpg, pid = repro / "stability" / "ddpg", repro / "stability" / "pid"
    kept = (ddpg / "stability.json").stat().st_mtime_ns
    # Killed during the PID's analysis, after the policy's: the PID's results are not all there.
    (repro / "stability" / ".done").unlink()
    (pid / "stability.json").unlink()
    res = run(make_cmd("reproduce-stability", tmp_path, repro))
    logged = res.stdout + res.stderr
    assert f"resume: {ddpg} is finished; skipped" in logged and f"resume: {pid} is unfinished; redoing it" in logged
    assert (ddpg / "stability.json").stat().st_mtime_ns == kept
    assert (pid / "stability.json").is_file() and (repro / "stability" / ".done").is_file()
