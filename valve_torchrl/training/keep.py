"""Which agent a stage keeps as its ``policy.pt``, and when the author's rule stops it (``train.keep``).

- ``last`` (the paper's reading): the agent at the end of the stage.
- ``first_above`` (the author's training options, ``reading=author_code``): MATLAB's
  ``SaveAgentCriteria='AverageReward'`` with ``SaveAgentValue = 700`` saves an agent at every
  episode whose running average return reaches 700, and ``StopTrainingCriteria='AverageReward'``
  with ``StopTrainingValue = 730`` stops training when it reaches 730; the average is over
  ``ScoreAveragingWindowLength = 50`` episodes. The kept agent is the *first* one saved: the
  agent at the end of the first episode whose running mean reaches ``train.keep_at``. The stage
  stops once the running mean reaches ``train.keep_stop_at``. A stage in which no running mean
  reaches ``keep_at`` keeps its last agent (the author's script saves the final agent too).

**Reading.** The toolbox's running average over the first episodes of a run, before 50 have been
played, is the mean of those played so far (``running_mean``); so is it here. The stage's
``checkpoint.pt`` stays its final state (what resumes, and what the next stage of a curriculum
starts from: the author's script saves the final agent, which the next grade loads); it also
holds the kept actor's weights (``kept``), so that ``policy=checkpoint.pt`` and ``policy.pt``
give the same policy.

Episodes come in rounds of ``env.num_envs``; the agent after a round is the first one there is
after its episodes, so with more than one env the kept agent is the one at the end of the round
whose episode first reached ``keep_at`` (with one env, the author's schedule, that is exact).
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from valve_torchrl.registry import Registry

__all__ = ["KEEP_RULES", "KeptAgent", "first_reaching", "running_mean"]

#: ``train.keep``: the options (the rule is :class:`KeptAgent`'s).
KEEP_RULES: Registry[str] = Registry("train.keep")
KEEP_RULES.add("last", "last")
KEEP_RULES.add("first_above", "first_above")


def running_mean(returns: list[float], k: int, window: int) -> float:
    """MATLAB's running average return after episode ``k`` (1-based): the mean of the last
    ``min(k, window)`` returns up to and including episode ``k``."""
    tail = returns[max(0, k - window):k]
    return sum(tail) / len(tail)


def first_reaching(returns: list[float], threshold: float, window: int, start: int = 0) -> int | None:
    """The first episode ``k > start`` (1-based) whose running mean reaches ``threshold``, or None."""
    for k in range(start + 1, len(returns) + 1):
        if running_mean(returns, k, window) >= threshold:
            return k
    return None


class KeptAgent:
    """The ``train.keep`` rule of one stage: watches the returns, snapshots the kept actor, stops.

    Its state (the kept episode and actor weights) is the checkpoint's ``kept`` entry.
    """

    def __init__(self, rule: str, keep_at: float, stop_at: float | None, window: int):
        KEEP_RULES.check(rule)
        self.rule, self.keep_at, self.stop_at, self.window = rule, float(keep_at), stop_at, int(window)
        self.episode: int | None = None  # the episode whose running mean first reached keep_at
        self.actor_state: dict[str, torch.Tensor] | None = None

    @property
    def active(self) -> bool:
        return self.rule == "first_above"

    def observe(self, returns: list[float], n_new: int, actor: nn.Module) -> None:
        """After a round of ``n_new`` episodes: keep ``actor`` if one of them first reached ``keep_at``."""
        if not self.active or self.episode is not None:
            return
        k = first_reaching(returns, self.keep_at, self.window, start=len(returns) - n_new)
        if k is not None:
            self.episode = k
            self.actor_state = {name: t.detach().clone() for name, t in actor.state_dict().items()}

    def stop_reason(self, returns: list[float], n_new: int) -> str | None:
        """Why the stage stops after this round (a running mean reached ``keep_stop_at``), or None."""
        if not self.active or self.stop_at is None:
            return None
        k = first_reaching(returns, self.stop_at, self.window, start=len(returns) - n_new)
        if k is None:
            return None
        mean = running_mean(returns, k, self.window)
        return (f"running mean return {mean:.1f} over the last {min(k, self.window)} episodes reached "
                f"train.keep_stop_at = {self.stop_at:g} at episode {k}")

    def actor(self, actor: nn.Module) -> nn.Module:
        """The actor to export and validate: a copy holding the kept weights, or ``actor`` itself."""
        if self.actor_state is None:
            return actor
        kept = copy.deepcopy(actor)
        kept.load_state_dict(self.actor_state)
        return kept

    def summary(self) -> dict:
        """What ``stage.json`` records of the rule (nothing under ``last``: the files stay as they were)."""
        return {"keep": self.rule, "kept_episode": self.episode} if self.active else {}

    def state_dict(self) -> dict:
        return {"episode": self.episode, "actor": self.actor_state}

    def load_state_dict(self, state: dict | None) -> None:
        state = state or {}
        self.episode = state.get("episode")
        self.actor_state = state.get("actor")
