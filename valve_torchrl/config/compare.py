"""Which keys of two resolved configs differ: what a resume checks before it continues a run.

``config_differences`` compares the config stored with a run's results (a checkpoint's
``config``, a job's ``.hydra/config.yaml``) with the one of the invocation that would continue it,
key by dotted key, lists of mappings entry by entry (``curriculum.stages[2].grade``). Keys matching
an ``ignore`` pattern are not compared: a key and everything under it (``logger`` covers
``logger.kind``), where ``[*]`` stands for any list index (``curriculum.stages[*].episodes``) and
``*`` for any part of one key.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from collections.abc import Iterable, Mapping
from typing import Any

from valve_torchrl.config.schemas import TrainConfig

__all__ = ["config_differences", "flatten", "ignored", "train_defaults"]

_ABSENT = "<absent>"


def flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    """``{dotted key: value}`` of a nested config; a list of mappings is flattened per entry."""
    if isinstance(node, Mapping):
        out: dict[str, Any] = {}
        for k, v in node.items():
            out.update(flatten(v, f"{prefix}{k}."))
        return out or {prefix[:-1]: {}}
    if isinstance(node, list) and node and all(isinstance(v, Mapping) for v in node):
        out = {}
        for i, v in enumerate(node):
            out.update(flatten(v, f"{prefix[:-1]}[{i}]."))
        return out
    return {prefix[:-1]: node}


@functools.cache
def train_defaults() -> dict[str, Any]:
    """The train schema's defaults, flattened (read-only: shared between callers).

    By the project's rule a key added to the schema keeps the old behaviour at its default, so a
    config written before the key existed reads as if it held the default (``config_differences``'s
    ``defaults``, a study's arms).
    """
    return flatten(dataclasses.asdict(TrainConfig()))


def _pattern(p: str) -> re.Pattern:
    """``[*]`` is any list index, ``*`` any part of one key; the pattern covers the keys under it too."""
    text = re.escape(p).replace(r"\[\*\]", r"\[\d+\]").replace(r"\*", r"[^.\[]*")
    return re.compile(rf"{text}(?:[.\[].*)?")


def ignored(key: str, patterns: Iterable[str]) -> bool:
    """Whether ``key`` matches one of ``patterns`` (see the module doc)."""
    return any(_pattern(p).fullmatch(key) for p in patterns)


def config_differences(stored: Mapping, current: Mapping, ignore: Iterable[str] = ("resume",),
                       defaults: Mapping | None = None) -> list[str]:
    """Dotted keys whose values differ between two configs, each with both values, sorted by key.

    ``defaults`` (a flattened config): a key that ``stored`` lacks is no difference when its
    current value is its default there (a key added to the schema since ``stored`` was written,
    left at its default, which by the project's rule keeps the old behaviour).
    """
    a, b = flatten(stored), flatten(current)
    patterns = tuple(ignore)
    defaults = defaults or {}

    def differs(k: str) -> bool:
        if k not in a and k in defaults and b.get(k, _ABSENT) == defaults[k]:
            return False
        return a.get(k, _ABSENT) != b.get(k, _ABSENT)

    return [f"{k}: {a.get(k, _ABSENT)!r} on disk, {b.get(k, _ABSENT)!r} now"
            for k in sorted(set(a) | set(b)) if not ignored(k, patterns) and differs(k)]
