"""Small file helpers: atomic writes and the no-overwrite guard for run directories."""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = ["RunDirError", "atomic_write_bytes", "atomic_write_json", "atomic_write_text", "guard_fresh", "jsonable",
           "read_json", "same_json"]


_UMASK = os.umask(0)
os.umask(_UMASK)


class RunDirError(FileExistsError):
    """A run would overwrite results that are already on disk."""


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename: all or nothing."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; results are meant to be shared
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def jsonable(obj: Any) -> Any:
    """``obj`` as JSON writes it: tensors and numpy scalars as numbers, a non-finite float as None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "item") and getattr(obj, "ndim", 1) == 0:
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None  # JSON has no NaN: a metric that does not apply is null
    return obj


def same_json(a: Any, b: Any) -> bool:
    """Whether ``a`` and ``b`` are the same once written as JSON (a float as written, a NaN as null)."""
    return json.dumps(jsonable(a), sort_keys=True) == json.dumps(jsonable(b), sort_keys=True)


def read_json(path: str | Path) -> Any:
    """A JSON file's content, or None if it is absent or unreadable (logged)."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        logging.getLogger(__name__).warning("cannot read %s: %s", path, err)
        return None


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(jsonable(obj), indent=2, sort_keys=False) + "\n")


def guard_fresh(directory: str | Path, names: Iterable[str]) -> None:
    """Refuse to run where any of ``names`` already exists: results are never overwritten."""
    directory = Path(directory)
    clash = [n for n in names if (directory / n).exists()]
    if clash:
        raise RunDirError(
            f"{directory} already holds {clash}; refusing to overwrite results. "
            "Choose a new run directory (hydra.run.dir=...) or move the old one."
        )
