"""``checkpoint.pt``: everything of a training stage that has state, written atomically.

It holds plain containers of tensors and numbers only, so it loads with
``torch.load(weights_only=True)``:

- ``loss``: the ``DDPGLoss`` state dict: actor, critic and both target networks;
- ``optim``: the Adam state (moments, step counts), ``exploration``: the noise module's state
  (its ``eps`` multiplier, i.e. the decayed sigma);
- ``replay``: the replay buffer's transitions (a fresh stage ignores them unless told to carry);
- ``rng``: the global torch RNG and the env's private generator;
- ``counters``: episodes, frames, updates, rounds, wall time, and the per-episode returns;
- ``signature``: spec and network shapes, checked before anything is loaded;
- ``config``: the resolved config of the run.
"""

from __future__ import annotations

import io
import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

from valve_torchrl.io import atomic_write_bytes

__all__ = ["CheckpointError", "check_signature", "load_checkpoint", "save_checkpoint"]

FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, corrupt, or for another network or spec."""


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` to ``path`` through a temporary file and a rename (never half-written)."""
    buf = io.BytesIO()
    torch.save({"format_version": FORMAT_VERSION, **state}, buf)
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint with ``weights_only=True``; a clear ``CheckpointError`` otherwise."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint: no file at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, OSError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError) as err:
        raise CheckpointError(f"checkpoint: {path} is corrupt or truncated ({type(err).__name__}: {err})") from None
    if not isinstance(state, dict) or state.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint: {path} is not a valve_torchrl checkpoint (format {FORMAT_VERSION})")
    return state


def check_signature(found: dict[str, Any], expected: dict[str, Any], path: str | Path) -> None:
    """Refuse a checkpoint whose specs or network shapes differ, saying what differs."""
    diffs = [f"{k}: checkpoint has {found.get(k)!r}, this run needs {v!r}"
             for k, v in expected.items() if found.get(k) != v]
    if diffs:
        raise CheckpointError(f"checkpoint: {path} does not match this run's networks or specs:\n  "
                              + "\n  ".join(diffs))
