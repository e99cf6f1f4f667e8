"""Bit-identity regression check: today's training and evaluation numbers, through the apps' CLI.

This is not a correctness test (the references are this code's own output, recorded at commit
4fa6098 on the 2-core development machine): it guards the promise that refactors, new options at
their defaults and speed-ups leave the published numbers unchanged. It runs the apps as a user
does, so it survives any internal restructuring. Float32 training is reproducible on one machine
class only (a CPU with other vector units may round differently), so it is marked slow and run by
developers (``pytest -m slow tests/regression``), not by CI.

Regenerate the references, after a change that is meant to move the numbers, with
``VALVE_REGEN_GOLDEN=1 pytest -m slow tests/regression`` and say so in the commit.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "fixtures" / "golden"
REGEN = os.environ.get("VALVE_REGEN_GOLDEN") == "1"
ENV = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "2", "HYDRA_FULL_ERROR": "1"}
QUIET = ["logger=none", "train.progress=false", "seed=0"]


def _run(args: list[str], timeout: int = 1800) -> None:
    res = subprocess.run([sys.executable, "-m", *args], cwd=ROOT, env=ENV, capture_output=True, text=True,
                         timeout=timeout)
    assert res.returncode == 0, f"{args}\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"


def _episodes(path: Path) -> list[dict[str, str]]:
    """``metrics.csv`` rows without the wall clock, the one column that may differ."""
    with path.open(newline="") as fh:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(fh)]


def _moved(name: str, value) -> str:
    """How ``value`` differs from the reference ``name`` ("" if it does not; regenerates it under REGEN)."""
    path = GOLDEN / name
    if REGEN:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(value, indent=1, sort_keys=True) + "\n")
        return ""
    assert path.is_file(), f"no reference {path}; generate it with VALVE_REGEN_GOLDEN=1"
    expected = json.loads(path.read_text())
    return "" if value == expected else f"{name} moved (first difference: {_first_difference(expected, value)})"


def _first_difference(a, b, where="") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                return _first_difference(a.get(k), b.get(k), f"{where}/{k}")
    if isinstance(a, list) and isinstance(b, list):
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            if x != y:
                return _first_difference(x, y, f"{where}[{i}]")
        if len(a) != len(b):
            return f"{where}: {len(a)} rows against {len(b)}"
    return f"{where}: {a!r} -> {b!r}"


def test_200_episode_training_and_its_evaluation_are_unchanged(tmp_path):
    run_dir = tmp_path / "train"
    _run(["valve_torchrl.train", "grade=I_1", "train.episodes=200", *QUIET, f"hydra.run.dir={run_dir}"])
    assert not (moved := _moved("train_I_1_200ep_metrics.json", _episodes(run_dir / "metrics.csv"))), moved
    for expt in ("expt1_constant", "expt2_benchmark", "expt5_arbitrary"):
        out = tmp_path / expt
        _run(["valve_torchrl.evaluate", f"experiment={expt}", "controllers=[pid,ddpg,capaci]",
              f"policy={run_dir / 'policy.pt'}", "figures=false", f"hydra.run.dir={out}"])
        assert not (moved := _moved(f"eval_{expt}_metrics.json", json.loads((out / "metrics.json").read_text()))), moved


def test_short_graded_curriculum_is_unchanged(tmp_path):
    run_dir = tmp_path / "graded"
    _run(["valve_torchrl.train", "curriculum=graded", "curriculum.budget_scale=0.03", *QUIET,
          f"hydra.run.dir={run_dir}"])
    stages = sorted((run_dir / "stages").iterdir())
    assert not (moved := _moved("train_graded_0p03_metrics.json", {s.name: _episodes(s / "metrics.csv") for s in stages})), moved
