"""Provenance of a pipeline run: package versions, the git commit, the steps' wall times.

:func:`write_provenance` records ``<reproduce_dir>/provenance.json`` (the Makefile's reproduce
targets call it after each step through ``reporting.timed``); the report's Provenance section
reads it back, with :func:`package_versions` and :func:`config_hash`.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import importlib.metadata
import logging
import platform
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

from valve_torchrl.io import atomic_write_json
from valve_torchrl.reporting.results import read_json

log = logging.getLogger(__name__)

__all__ = ["PACKAGES", "config_hash", "package_versions", "write_provenance"]

#: Distributions whose versions provenance records.
PACKAGES = ("torch", "torchrl", "tensordict", "hydra-core", "omegaconf", "control", "numpy", "scipy")


def package_versions() -> dict[str, str | None]:
    """Versions of python, the packages of :data:`PACKAGES` (None if absent) and the platform."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for pkg in PACKAGES:
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            out[pkg] = None
    out["platform"] = platform.platform()
    return out


def config_hash(path: str | Path) -> str | None:
    """sha256 (hex) of a file's bytes, or None if it is absent."""
    path = Path(path)
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def _git_commit() -> str | None:
    """The checkout's ``HEAD`` commit (read only), or None outside a git checkout."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parents[2],
                             capture_output=True, text=True, timeout=5, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _as_datetime(v: str | dt.datetime | None) -> dt.datetime | None:
    if v is None:
        return None
    d = dt.datetime.fromisoformat(v) if isinstance(v, str) else v
    return d if d.tzinfo else d.replace(tzinfo=dt.UTC)


def write_provenance(reproduce_dir: str | Path, steps: Mapping[str, float], *,
                     started: str | dt.datetime | None = None,
                     finished: str | dt.datetime | None = None) -> Path:
    """Record the pipeline's wall times and environment in ``<reproduce_dir>/provenance.json``.

    Call it once at the end of the pipeline with every step's time, or after each step: the
    steps merge with those already recorded (a step named again is replaced), and ``started``
    stays the first call's.

    Parameters
    ----------
    reproduce_dir : str or Path
        The reproduce run directory.
    steps : mapping
        ``{step name: wall time, s}``, e.g. ``{"train": 512.3, "eval": 41.0}``.
    started, finished : str or datetime, optional
        ISO 8601 times (naive ones are taken as UTC). ``finished`` defaults to now; ``started`` to
        the recorded one, else ``finished`` minus the sum of all steps.

    Returns
    -------
    Path
        The file written. Its content: ``{"started": iso, "finished": iso, "wall_s": float
        (finished - started), "steps": {name: s}, "steps_wall_s": float (their sum), "versions":
        {python, torch, ..., platform}, "git_commit": str or null, "argv": [...]}``.
    """
    path = Path(reproduce_dir) / "provenance.json"
    old = read_json(path)
    if old is None and path.is_file():
        # Unreadable (cut by a kill, edited): the steps it held are lost to this record, so it is
        # kept beside the new one for a person to read, not overwritten unseen
        aside = path.with_name("provenance.json.unreadable")
        path.replace(aside)
        log.error("%s could not be read; moved to %s: the record restarts from this step", path, aside)
    old = old or {}
    all_steps = {**old.get("steps", {}), **{str(k): float(v) for k, v in steps.items()}}
    end = _as_datetime(finished) or dt.datetime.now(dt.UTC)
    start = _as_datetime(started) or _as_datetime(old.get("started")) or (
        end - dt.timedelta(seconds=sum(all_steps.values())))
    doc = {
        "started": start.isoformat(),
        "finished": end.isoformat(),
        "wall_s": (end - start).total_seconds(),
        "steps": all_steps,
        "steps_wall_s": sum(all_steps.values()),
        "versions": package_versions(),
        "git_commit": _git_commit(),
        "argv": list(sys.argv),
    }
    atomic_write_json(path, doc)
    return path
