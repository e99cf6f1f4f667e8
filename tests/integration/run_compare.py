"""Reading two training runs' outputs for comparison (shared by the integration tests).

``rows``: a ``metrics.csv`` without its wall-clock column; ``flat``: every leaf of a checkpoint
by path, without the wall clock and the run's composed config. Not a test module: imported by
name (pytest puts this folder on ``sys.path``).
"""

from __future__ import annotations

import csv
from pathlib import Path


def rows(path) -> list[dict]:
    """``metrics.csv``'s rows as dicts of strings, the ``wall_s`` column left out."""
    with Path(path).open(newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def flat(obj, prefix: str = "") -> dict:
    """Every leaf of a checkpoint, by path (but the wall clock and the run's composed config)."""
    if isinstance(obj, dict):
        return {k: v for key, value in obj.items() if key not in ("config", "wall_s")
                for k, v in flat(value, f"{prefix}/{key}").items()}
    if isinstance(obj, list | tuple):
        return {k: v for j, value in enumerate(obj) for k, v in flat(value, f"{prefix}/{j}").items()}
    return {prefix: obj}
