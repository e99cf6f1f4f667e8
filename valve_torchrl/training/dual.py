"""``TravelDual``: a travel budget as a constraint, by dual ascent on the travel price (issue 15).

A fixed ``reward.travel_weight`` does not give an agent of low valve travel that still tracks
(README "Studies": too low, and the agent keeps its limit cycle; a little higher, and it stops the
valve). The standard tool for "the best return subject to a cost budget" is the Lagrangian
relaxation of the constrained MDP (Altman 1999, *Constrained Markov Decision Processes*), trained
by dual ascent on the multiplier beside the primal learner (Ray, Achiam & Amodei 2019,
"Benchmarking Safe Exploration in Deep RL": PPO-/TRPO-Lagrangian; SAC-Lagrangian alike):

    reward_t = r_t - lambda * travel_t                       (travel_t: % of valve travel in step t)
    lambda  <- max(0, lambda + eta * (mean_t travel_t - b))  (once per collection round)

with ``b = reward.travel_budget`` (% per agent step), ``eta = reward.travel_dual_lr`` and
``lambda_0 = reward.travel_weight``. The mean is over the agent's own frames of the round (the
transitions it stores: every counted episode's steps), so ``lambda`` rises while the agent
overspends its budget and falls, to 0 at most, while it is under. The update takes effect from the
next round on: the round's episodes are all priced at one ``lambda`` (the one ``metrics.csv``
logs beside them).

Decisions (README "Studies"):

- ``lambda`` is part of the agent's training state, like its exploration state: it is saved in
  every checkpoint (``travel_dual``), restored on resume (bit for bit: a Python float), and a stage
  warm-started from another's checkpoint (the next curriculum stage, or ``init_from``) starts from
  that checkpoint's ``lambda`` when it holds one, else from ``lambda_0``. A harder grade thus starts
  at the price the agent had learned to meet its budget at, not at ``lambda_0`` again. A stage
  without a budget ignores a checkpoint's multiplier: its price is its own ``reward.travel_weight``.
- The rule is plain dual (sub)gradient ascent with projection on ``lambda >= 0``, no PID-Lagrangian
  damping or rate clipping: one well-understood step size, ``eta``.
"""

from __future__ import annotations

import math
from typing import Any

from valve_torchrl.config import RewardConfig

__all__ = ["TravelDual", "make_travel_dual"]


class TravelDual:
    """The travel price of one agent under a travel budget (see the module docstring).

    Parameters
    ----------
    budget : float
        ``b``, % of valve travel per agent step, ``> 0``.
    lr : float
        ``eta``, the dual step, reward weight per (% per step) of excess, ``> 0``.
    weight : float
        ``lambda_0 >= 0``, reward per % of valve travel.
    """

    def __init__(self, budget: float, lr: float, weight: float):
        for key, value, ok in (("budget", budget, budget > 0), ("lr", lr, lr > 0), ("weight", weight, weight >= 0)):
            if not (math.isfinite(value) and ok):
                raise ValueError(f"TravelDual: {key} must be {'>= 0' if key == 'weight' else '> 0'} and finite, "
                                 f"got {value!r}")
        self.budget, self.lr, self.weight = float(budget), float(lr), float(weight)
        self.last_travel: float | None = None  # the last round's mean travel per step, % (None: no round yet)

    def update(self, travel_per_step: float) -> float:
        """One round's dual step from the agent's mean travel per step (%) over its frames; the new ``lambda``."""
        t = float(travel_per_step)
        if not math.isfinite(t) or t < 0:
            raise ValueError(f"TravelDual.update: mean travel per step must be >= 0 and finite, got {t!r}")
        self.last_travel = t
        self.weight = max(0.0, self.weight + self.lr * (t - self.budget))
        return self.weight

    def state_dict(self) -> dict[str, Any]:
        """The checkpoint's ``travel_dual`` entry (plain floats: ``torch.load(weights_only=True)``)."""
        return {"weight": self.weight, "budget": self.budget, "lr": self.lr, "last_travel": self.last_travel}

    def load_state_dict(self, state: dict[str, Any] | None) -> None:
        """Continue from a checkpoint's ``lambda`` (the budget and step stay this run's config)."""
        if state is None:
            return
        weight = float(state["weight"])
        if not (math.isfinite(weight) and weight >= 0):
            raise ValueError(f"travel_dual: the checkpoint's multiplier must be >= 0 and finite, got {weight!r}")
        self.weight = weight
        self.last_travel = state.get("last_travel")


def make_travel_dual(reward: RewardConfig) -> TravelDual | None:
    """The stage's ``TravelDual`` under ``reward.travel_budget``; ``None`` without a budget (today's run)."""
    if reward.travel_budget is None:
        return None
    return TravelDual(reward.travel_budget, reward.travel_dual_lr, reward.travel_weight)

