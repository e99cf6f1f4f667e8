"""The five apps from the command line: refused re-runs, clear errors, failed jobs, resume.

Every test runs the real command line in a subprocess (what a user types), and each run exits
early or simulates a few seconds, so the file stays cheap. ``valve_torchrl.apps.RunGuard`` is
what the apps' YAML registers for all of this.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from valve_torchrl.config import CONF_DIR

ROOT = CONF_DIR.parent
PAST = 1_600_000_000  # an mtime in 2020, set on every planted file


def app(name: str, *args: str, full_error: bool = False, timeout: int = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    env["WANDB_MODE"] = "offline"
    if full_error:
        env["HYDRA_FULL_ERROR"] = "1"
    return subprocess.run([sys.executable, "-m", f"valve_torchrl.{name}", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=ROOT)


def snapshot(root: Path) -> dict[str, tuple[bytes, float]]:
    """Every file under `root`: its bytes and mtime."""
    return {str(p.relative_to(root)): (p.read_bytes(), p.stat().st_mtime) for p in root.rglob("*") if p.is_file()}


def plant(root: Path, files: dict[str, str]) -> dict[str, tuple[bytes, float]]:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        os.utime(path, (PAST, PAST))
    return snapshot(root)


PROVENANCE = {".hydra/config.yaml": "seed: 7  # the run that made these results\n",
              ".hydra/hydra.yaml": "hydra: {job: {num: 0}}\n", ".hydra/overrides.yaml": "- seed=7\n"}


# The train app's case is the one the report's provenance hash depends on; the others are slow
# only because each app start costs seconds on a shared 2-core machine.
@pytest.mark.parametrize(("name", "results", "args"), [
    ("train", {"training.json": "{}\n", "policy.pt": "not really a policy"}, ["train.progress=false"]),
    pytest.param("evaluate", {"metrics.json": "{}\n", "trace.csv": "t\n"}, ["experiment=expt1_constant"],
                 marks=pytest.mark.slow),
    pytest.param("stability", {"stability.json": "{}\n"}, ["controller=pid"], marks=pytest.mark.slow),
    ("frontier", {"frontier.json": "{}\n", "frontier.csv": "Kp\n"}, ["experiment=expt1_constant"]),
])
def test_a_refused_rerun_leaves_results_and_provenance_as_they_were(name, results, args, tmp_path):
    """Hydra writes .hydra/ before the task runs; here it is written only where the run goes on."""
    run_dir = tmp_path / "run"
    before = plant(run_dir, {**results, **PROVENANCE})
    res = app(name, *args, f"hydra.run.dir={run_dir}")
    assert res.returncode == 1
    assert "RunDirError: " in res.stderr and "refusing to overwrite results" in res.stderr
    assert "Traceback" not in res.stderr  # a user error: the message alone
    after = snapshot(run_dir)
    assert set(after) - set(before) == {f"{name}.log"}  # Hydra's job log is the only new file
    assert {k: after[k] for k in before} == before  # every byte and mtime as it was


@pytest.mark.parametrize(("name", "args", "message"), [
    ("report", ["reproduce_dir={tmp}/nowhere"], "FileNotFoundError: reproduce_dir: {tmp}/nowhere"),
    pytest.param("train", ["sim.dt=-1"], "ConfigError: sim.dt must be > 0 s, got -1.0", marks=pytest.mark.slow),
    pytest.param("stability", ["controller=pid", "sim.dt=-1"], "ConfigError: sim.dt must be > 0 s, got -1.0",
                 marks=pytest.mark.slow),
    ("frontier", ["experiment=expt1_constant", "sim.dt=-1"], "ConfigError: sim.dt must be > 0 s, got -1.0"),
])
def test_a_config_error_prints_its_message_without_a_traceback(name, args, message, tmp_path):
    res = app(name, *(a.format(tmp=tmp_path) for a in args), f"hydra.run.dir={tmp_path / 'run'}")
    assert res.returncode == 1
    assert message.format(tmp=tmp_path) in res.stderr
    assert "Traceback" not in res.stderr


def test_resume_over_results_without_provenance_is_refused_and_writes_none(tmp_path):
    """RunGuard used to write this invocation's .hydra/ first, so that resume took the results as its own."""
    run_dir = tmp_path / "run"
    before = plant(run_dir, {"metrics.json": "{}\n", "trace.csv": "t\n"})
    res = app("evaluate", "experiment=expt1_constant", "figures=false", "resume=true", f"hydra.run.dir={run_dir}")
    assert res.returncode == 1
    assert "holds results but no .hydra/config.yaml" in res.stderr and "Traceback" not in res.stderr
    after = snapshot(run_dir)
    assert set(after) - set(before) == {"evaluate.log"} and {k: after[k] for k in before} == before


def test_hydra_full_error_still_shows_the_traceback(tmp_path):
    res = app("evaluate", "sim.dt=-1", f"hydra.run.dir={tmp_path}", full_error=True)
    assert res.returncode == 1
    assert "Traceback (most recent call last)" in res.stderr
    assert "ConfigError: sim.dt must be > 0 s, got -1.0" in res.stderr
    assert "check_ranges" in res.stderr  # the frames where it was raised, not only Hydra's


@pytest.mark.slow
def test_a_fresh_run_writes_the_provenance_hydra_would(tmp_path):
    """Against Hydra's own writer (``hydra.output_subdir=.hydra``, which RunGuard leaves alone)."""
    over = ["experiment=expt1_constant", "sim.duration=10", "figures=false"]
    assert app("evaluate", *over, f"hydra.run.dir={tmp_path / 'guard'}").returncode == 0
    assert app("evaluate", *over, f"hydra.run.dir={tmp_path / 'hydra'}", "hydra.output_subdir=.hydra").returncode == 0
    ours, theirs = tmp_path / "guard" / ".hydra", tmp_path / "hydra" / ".hydra"
    for name in ("config.yaml", "overrides.yaml"):
        assert (ours / name).read_bytes() == (theirs / name).read_bytes(), name
    a, b = (yaml.safe_load((d / "hydra.yaml").read_text())["hydra"] for d in (ours, theirs))
    assert a["output_subdir"] is None and b["output_subdir"] == ".hydra"
    assert a["runtime"]["output_dir"] == str(tmp_path / "guard") and a["job"] == b["job"]
    assert a["runtime"]["choices"] == b["runtime"]["choices"] and a["overrides"]["task"] == b["overrides"]["task"]


def test_an_evaluate_multirun_reports_every_failed_job_and_resumes(tmp_path):
    sweep = tmp_path / "sweep"
    over = ["experiment=expt1_constant", "figures=false", f"hydra.sweep.dir={sweep}"]
    res = app("evaluate", "-m", "sim.duration=20,-5,30,0", *over)
    assert res.returncode == 1, "a failed job fails the multirun"
    assert "Traceback" not in res.stderr  # user errors: their messages alone
    # every failed job, not only the first, at the end of the multirun
    summary = res.stderr[res.stderr.index("2 job(s) of this multirun failed:"):]
    assert f"job 1 ({sweep / '1'}): ConfigError: sim.duration must be > 0 s, got -5.0" in summary
    assert f"job 3 ({sweep / '3'}): ConfigError: sim.duration must be > 0 s, got 0.0" in summary
    for failed, value in ((1, "-5.0"), (3, "0.0")):  # error.txt, as train jobs leave it
        text = (sweep / str(failed) / "error.txt").read_text()
        assert text.startswith(f"ConfigError: sim.duration must be > 0 s, got {value}") and "Traceback" in text
    assert not (sweep / ".failed_jobs").exists()
    finished = snapshot(sweep / "0")
    first_metrics = (sweep / "2" / "metrics.json").read_bytes()

    # Job 2 killed between its trace and its metrics, job 1's bad value fixed, job 3's not:
    # resume skips 0, redoes 2, runs 1 afresh (its directory held no results) and 3 fails again.
    (sweep / "2" / "metrics.json").unlink()
    res = app("evaluate", "-m", "sim.duration=20,5,30,0", *over, "resume=true")
    assert res.returncode == 1
    summary = res.stderr[res.stderr.index("1 job(s) of this multirun failed:"):]
    assert f"job 3 ({sweep / '3'}): ConfigError: sim.duration must be > 0 s, got 0.0" in summary
    logged = res.stdout + res.stderr  # Hydra logs to the console's stdout
    assert "is finished; skipped" in logged and "is unfinished; redoing it (removed ['trace.csv'])" in logged
    assert snapshot(sweep / "0") == {**finished, "evaluate.log": snapshot(sweep / "0")["evaluate.log"]}
    assert (sweep / "2" / "metrics.json").read_bytes() == first_metrics  # redone: the same numbers
    assert (sweep / "1" / "metrics.json").is_file() and not (sweep / "1" / "error.txt").exists()
    assert "sim.duration=5" in (sweep / "1" / ".hydra" / "overrides.yaml").read_text()  # what made its results
