"""``TrainingState``: the counters of a training stage, checkpointed with ``state_dict``."""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field, fields
from typing import Any

__all__ = ["TrainingState"]


@dataclass
class TrainingState:
    """Where a stage stands; ``state_dict()`` is the checkpoint's ``counters`` entry.

    Attributes
    ----------
    episodes, frames, updates, rounds : int
        Counted episodes, stored transitions, gradient updates and finished collection rounds.
    wall_s : float
        Training wall time so far, s (resumed runs continue it).
    returns : list of float
        Every counted episode's return (unscaled reward), in order.
    done, promoted, stopped, reason
        Whether the stage is finished, whether the promotion rule or ``train.keep``'s stop rule
        (``train.keep_stop_at``) ended it, and why it ended.
    validation : dict
        The last validation of the fixed scenario: ``episode``, ``iae``, ``settling_time_s``, ...
    """

    episodes: int = 0
    frames: int = 0
    updates: int = 0
    rounds: int = 0
    wall_s: float = 0.0
    returns: list[float] = field(default_factory=list)
    done: bool = False
    promoted: bool = False
    stopped: bool = False
    reason: str = ""
    validation: dict[str, float] = field(default_factory=dict)

    def ended_by_rule(self) -> bool:
        """Whether a rule ended the stage (promotion, or ``train.keep``'s stop), not its budget: a
        raised budget does not reopen it. A checkpoint older than ``stopped`` names the stop's key
        in its reason."""
        return self.promoted or self.stopped or "train.keep_stop_at" in self.reason

    def state_dict(self) -> dict[str, Any]:
        """A plain copy of the counters (containers of numbers: ``torch.load(weights_only=True)``)."""
        return copy.deepcopy(asdict(self))

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict`; keys a checkpoint lacks keep their defaults."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(state) - known)
        if unknown:
            raise ValueError(f"training state: unknown counters {unknown}")
        defaults = TrainingState()
        for name in known:
            setattr(self, name, copy.deepcopy(state.get(name, getattr(defaults, name))))
