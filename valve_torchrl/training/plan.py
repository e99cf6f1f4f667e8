"""``TrainPlan``: what the train app hands to ``training.curriculum.run_training``.

A module of its own so that the apps' boundary (``entry``) can build it without importing the
training stack (TorchRL's collectors and losses): the evaluate app does not need those.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from valve_torchrl.config import TrainConfig

__all__ = ["AGENTS_FILE", "BATCHABLE", "AgentRun", "TrainPlan", "agent_points"]

#: The top file of a run of several agents (``training.agents``): which agents, where.
AGENTS_FILE = "agents.json"


@dataclass
class TrainPlan:
    """The run and its stages' configs (``entry.train_plan`` builds it from the composed config).

    Attributes
    ----------
    cfg : TrainConfig
        The run (``curriculum.stages`` null: one stage at ``grade=``).
    stage_cfgs : list of TrainConfig
        One per stage: the run's config with that stage's grade, and so its plant and valve
        (one stage: ``[cfg]``).
    resolved : dict
        The composed config, resolved, as written to every checkpoint.
    agents : list of AgentRun
        With ``train.agents`` > 1 (or an axis): each agent's run, as a separate run would be
        planned (``training.agents``); empty for one agent.
    """

    cfg: TrainConfig
    stage_cfgs: list[TrainConfig]
    resolved: dict
    agents: list[AgentRun] = field(default_factory=list)

    #: Keys of ``resolved`` that no compiled graph sees: the seed and how the run is kept.
    NOT_COMPILED = ("seed", "resume", "init_from", "train", "logger", "threads", "hydra")

    @property
    def graph_signature(self) -> str:
        """The run's configuration without :attr:`NOT_COMPILED`, as JSON: runs of one sweep that
        differ only in seed share it (``agents.builder.forget_graphs_unless``)."""
        kept = {k: v for k, v in self.resolved.items() if k not in self.NOT_COMPILED}
        train = self.resolved.get("train", {})
        kept["train"] = {k: train.get(k) for k in ("agents", "agents_matmul")}  # the stack's graphs
        return json.dumps(kept, sort_keys=True, default=str)


@dataclass
class AgentRun:
    """One agent of a run of several: its directory and the plan of its separate run.

    Attributes
    ----------
    index : int
        Its place in the stack (its slice of the env batch).
    name : str
        Its directory under the run's, ``<index>_<overrides>`` as a Hydra multirun names its jobs
        (``3_reward.scale:10+seed:1``): the run directory reads as a multirun directory.
    values : dict
        What sets this agent apart: ``seed`` and the axes' keys, with their values.
    plan : TrainPlan
        The plan its separate run would get: the run's config with ``seed``, the axes' values,
        ``train.agents=1`` and no axes.
    """

    index: int
    name: str
    values: dict[str, object]
    plan: TrainPlan

    @property
    def overrides(self) -> list[str]:
        """``key=value`` of :attr:`values`: the command-line overrides of its separate run."""
        return [f"{key}={value!r}" for key, value in sorted(self.values.items())]


#: Keys an axis may vary over the agents of one run (``train.axes``), and where each enters the
#: stacked computation. Anything else (network widths, the algorithm, the grade, the env's
#: shape) changes shapes or the env itself: a Hydra multirun job, not an agent of a stack.
BATCHABLE = {
    "reward.scale": "the RewardScaling transform, one scale per env",
    "reward.travel_weight": "the env's travel price, one per env (ValveEnv.set_travel_weight); lambda_0 under a budget",
    "reward.travel_budget": "each agent's own multiplier (training.dual), set on its envs' travel price",
    "reward.travel_dual_lr": "each agent's own multiplier (training.dual)",
    "exploration.sigma_pct": "each agent's own exploration module",
    "exploration.theta": "each agent's own exploration module",
    "exploration.decay": "each agent's own exploration module",
    "agent.gamma": "the stacked value estimator, one gamma per agent",
    "agent.lr_actor": "each agent's own Adam",
    "agent.lr_critic": "each agent's own Adam",
    "agent.tau": "each agent's own soft target update",
    "agent.grad_clip": "each agent's own clipping threshold",
}


def agent_points(agents: int, axes: dict[str, list[float]], seed: int) -> list[dict[str, object]]:
    """Each agent's overrides: every point of the axes over the seeds ``seed .. seed + agents - 1``.

    The axes' lists are zipped into points (all of one length); agent ``j * agents + r`` is point
    ``j`` at seed ``seed + r``. Raises ``ConfigError`` naming the key of a bad request.
    """
    from valve_torchrl.config import ConfigError

    if not isinstance(agents, int) or agents < 1:
        raise ConfigError(f"train.agents must be an integer >= 1, got {agents!r}")
    unknown = sorted(set(axes) - set(BATCHABLE))
    if unknown:
        raise ConfigError(f"train.axes: {unknown} cannot vary over the agents of one run; batchable keys are "
                          f"{sorted(BATCHABLE)} (axes that change shapes or the env are Hydra multirun jobs: -m)")
    for key, values in axes.items():
        if not isinstance(values, list | tuple) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in values):
            raise ConfigError(f"train.axes.{key} must be a list of numbers, got {values!r}")
    axes = {key: [float(v) for v in values] for key, values in axes.items()}
    lengths = {key: len(values) for key, values in axes.items()}
    if any(n == 0 for n in lengths.values()) or len(set(lengths.values())) > 1:
        raise ConfigError(f"train.axes: every key needs the same number (>= 1) of values, got {lengths}")
    points = [dict(zip(axes, values, strict=True)) for values in zip(*axes.values(), strict=True)] or [{}]
    return [{**point, "seed": seed + r} for point in points for r in range(agents)]
