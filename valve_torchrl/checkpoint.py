"""``checkpoint.pt``: everything of a training stage that has state, written atomically.

It holds plain containers of tensors and numbers only, so it loads with
``torch.load(weights_only=True)``:

- ``loss``: the ``DDPGLoss`` state dict: actor, critic and both target networks;
- ``optim``: the Adam state (moments, step counts), ``exploration``: the noise module's state
  (its ``eps`` multiplier, i.e. the decayed sigma);
- ``replay``: the replay buffer's transitions (a fresh stage ignores them unless told to carry);
- ``rng``: the global torch RNG (``torch``) and the env's private generator (``env``); an agent of
  ``train.agents`` on CUDA also has ``torch_device``, its device stream (``training.agents.AgentStreams``);
- ``counters``: episodes, frames, updates, rounds, wall time, and the per-episode returns;
- ``signature``: spec and network shapes, checked before anything is loaded;
- ``config``: the resolved config of the run.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import Any

import torch

from valve_torchrl.io import atomic_write_bytes

__all__ = ["CheckpointError", "check_signature", "load_checkpoint", "require_keys", "save_checkpoint"]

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
    """Load a checkpoint with ``weights_only=True``; a clear ``CheckpointError`` otherwise.

    ``weights_only`` rebuilds tensors and plain containers only, so a file from anywhere can be
    read without running code; what it holds is then checked: the format version and a
    ``signature`` mapping.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint: no file at {path}")
    if _is_torchscript_archive(path):
        raise CheckpointError(f"checkpoint: {path} is a TorchScript archive (code), not a checkpoint; it is not "
                              "loaded. A TorchScript policy is given under a name that is not checkpoint*.pt or "
                              "*.ckpt, and only if you trust it")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        # weights_only's restricted unpickler meets arbitrary bytes with whatever its opcode
        # table gives (UnpicklingError, RuntimeError, EOFError, but also KeyError, IndexError,
        # UnicodeDecodeError): any failure here means the file is not a readable checkpoint.
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise CheckpointError(f"checkpoint: {path} is corrupt or truncated, or not a checkpoint "
                              f"({type(err).__name__}: {first})") from None
    if not isinstance(state, dict) or state.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint: {path} is not a valve_torchrl checkpoint (format {FORMAT_VERSION})")
    require_keys(state, ("signature",), path)  # checked before anything is loaded from it
    if not isinstance(state["signature"], dict):
        raise CheckpointError(f"checkpoint: {path} has a signature that is not a mapping")
    return state


def _is_torchscript_archive(path: Path) -> bool:
    """Whether ``path`` is a zip holding TorchScript ``code/`` (reads the names only, runs nothing)."""
    try:
        with zipfile.ZipFile(path) as zf:
            return any("/code/" in name for name in zf.namelist())
    except (zipfile.BadZipFile, OSError, ValueError):
        return False


def require_keys(state: dict[str, Any], keys: tuple[str, ...], path: str | Path, where: str = "") -> None:
    """Refuse a checkpoint (or one of its entries) that lacks any of ``keys``, naming them."""
    missing = [k for k in keys if k not in state]
    if missing:
        raise CheckpointError(f"checkpoint: {path} has no {', '.join(map(repr, missing))}{where}; "
                              "it was not written by this package's training, or by an older version")


def check_signature(found: dict[str, Any], expected: dict[str, Any], path: str | Path) -> None:
    """Refuse a checkpoint whose specs or network shapes differ, saying what differs."""
    diffs = [f"{k}: checkpoint has {found.get(k)!r}, this run needs {v!r}"
             for k, v in expected.items() if found.get(k) != v]
    if diffs:
        raise CheckpointError(f"checkpoint: {path} does not match this run's networks or specs:\n  "
                              + "\n  ".join(diffs))
