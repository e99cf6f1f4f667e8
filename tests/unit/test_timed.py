"""The pipeline steps' timer: a step's wall time into provenance.json, but not a `make -n` dry run's."""

import json
import sys

import pytest

from valve_torchrl.reporting import timed


@pytest.mark.parametrize("flags, dry", [
    ("n", True), ("kn", True), ("n -j2 --jobserver-auth=3,4", True), ("ns --no-print-directory", True),
    ("", False), ("s", False), ("k", False), (" -- X=1", False), ("--no-print-directory", False),
    ("-j2 --jobserver-auth=3,4", False), ("X=n", False),
])
def test_a_make_dry_run_is_read_from_makeflags_first_word(flags, dry):
    # GNU make 4.3's MAKEFLAGS, as `make -n`, `make -k -n`, `make -n -j2`, `make X=1` ... write it
    assert timed.under_make_dry_run({"MAKEFLAGS": flags}) is dry
    assert timed.under_make_dry_run({}) is False


def test_a_step_records_its_time_but_not_under_make_dry_run(tmp_path, monkeypatch):
    cmd = ["--dir", str(tmp_path / "run"), "--step", "train", "--", sys.executable, "-c", "pass"]
    monkeypatch.setenv("MAKEFLAGS", "n --no-print-directory")
    assert timed.main(cmd) == 0
    assert not (tmp_path / "run" / "provenance.json").exists()
    monkeypatch.setenv("MAKEFLAGS", " --no-print-directory")
    assert timed.main(cmd) == 0
    steps = json.loads((tmp_path / "run" / "provenance.json").read_text())["steps"]
    assert list(steps) == ["train"] and steps["train"] > 0
    failing = ["--dir", str(tmp_path / "run"), "--step", "eval", "--", sys.executable, "-c", "raise SystemExit(3)"]
    assert timed.main(failing) == 3  # passed through, nothing recorded
    assert list(json.loads((tmp_path / "run" / "provenance.json").read_text())["steps"]) == ["train"]
