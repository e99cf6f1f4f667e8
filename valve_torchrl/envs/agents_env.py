"""N agents' training envs as one batched ``ValveEnv``: agent ``i`` owns envs ``[i E, (i + 1) E)``.

A separate run of agent ``i`` has a ``ValveEnv`` of ``E`` envs whose private generator is seeded
with its seed, and every reset draws the reference, the initial flow and the noise tables of the
envs being reset from that generator (``ValveEnv._draw_episodes``). :class:`AgentsValveEnv` keeps
one generator per agent, seeded as that agent's separate run seeds its env, and draws each
agent's envs from its own generator, in the same order: so each agent's slice of the batch sees
exactly the episodes its separate run sees, whichever other agents share the batch. The physics
is the shared ``LoopEngine`` on the whole batch (its per-env arithmetic does not depend on the
batch size; the one matrix product of a period rounds row by row alike, tested).

``make_agents_env`` wraps it in the training transforms of ``envs.make_env``, with one reward
scale per agent when ``reward.scale`` differs between agents (a batchable axis).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torchrl.envs import RewardScaling, TransformedEnv

from valve_torchrl.config import EnvConfig, RewardConfig
from valve_torchrl.envs.transforms import make_env
from valve_torchrl.envs.valve_env import ValveEnv
from valve_torchrl.plant.signals import Disturbances

__all__ = ["AgentsValveEnv", "make_agents_env"]


class AgentsValveEnv(ValveEnv):
    """A ``ValveEnv`` of ``len(seeds) * envs_per_agent`` envs with one generator per agent.

    Parameters
    ----------
    seeds : sequence of int
        Each agent's env seed (what its separate run passes to ``ValveEnv(seed=...)``).
    envs_per_agent : int
        ``E``; ``batch_size`` must be ``(len(seeds) * E,)``.
    **kwargs
        ``ValveEnv``'s.
    """

    def __init__(self, batch_size=(1,), *, seeds: Sequence[int], envs_per_agent: int, seed: int | None = None,
                 **kwargs):
        n = len(seeds)
        if n < 1 or tuple(batch_size) != (n * envs_per_agent,):
            raise ValueError(f"AgentsValveEnv: batch_size must be ({n} agents x {envs_per_agent} envs,), "
                             f"got {tuple(batch_size)}")
        self.envs_per_agent = int(envs_per_agent)
        self.agent_seeds = [int(s) for s in seeds]
        super().__init__(batch_size, seed=self.agent_seeds[0], **kwargs)

    def _set_seed(self, seed: int | None) -> None:
        super()._set_seed(seed)
        self.generators = []
        for s in self.agent_seeds:
            g = torch.Generator(device=self.device)
            g.manual_seed(s)
            self.generators.append(g)

    def _draw_episodes(self, n: int, mask: torch.Tensor | None):
        """Each agent's envs drawn from its own generator, concatenated in env order."""
        E = self.envs_per_agent
        parts = []
        for i, g in enumerate(self.generators):
            n_i = E if mask is None else int(mask[i * E:(i + 1) * E].sum())
            if n_i:
                self.rng = g  # ValveEnv draws from self.rng
                parts.append(super()._draw_episodes(n_i, None))
        self.rng = self.generators[0]
        refs, y0s, drawn = zip(*parts, strict=True)
        tables = {key: torch.cat([d[key] for d in drawn]) for key in drawn[0]}
        return torch.cat(refs), torch.cat(y0s), tables


def make_agents_env(env_cfg: EnvConfig, reward_cfgs: Sequence[RewardConfig], *, seeds: Sequence[int],
                    plant_kind: str, k: float, T: float, L, f_s, f_d, sim_dt: float, agent_dt: float,
                    disturbances: Disturbances | None = None, **env_kwargs) -> TransformedEnv:
    """``make_env`` for ``len(seeds)`` agents of ``env_cfg.num_envs`` envs each (see the module doc).

    ``reward_cfgs`` holds each agent's reward config; they may differ in ``scale``, ``travel_weight``,
    ``travel_budget`` and ``travel_dual_lr`` only (``training.plan.BATCHABLE``). Where the scales
    differ, the ``RewardScaling`` transform gets one scale per env (its agent's): the same float32
    product per reward as each separate run's, ``x 1`` included, which is exact. Where the travel
    weights differ, each env's travel price is its agent's (``ValveEnv.set_travel_weight``); an
    agent at weight 0 beside one that is not pays ``r - 0 x travel = r``, its separate run's reward
    exactly. The budgets' multipliers are the training loop's (``training.dual``).
    ``env_kwargs``: ``make_env``'s own (``io``, ``valve_clip``, ``valve_boundary``).
    """
    E, n = env_cfg.num_envs, len(seeds)
    if len(reward_cfgs) != n:
        raise ValueError(f"make_agents_env: {len(reward_cfgs)} reward configs for {n} agents")
    scales = [float(r.scale) for r in reward_cfgs]
    first = reward_cfgs[0]
    if first.clip is None and any(s != 1.0 for s in scales):  # build the scaling transform at all
        first = type(first)(**{**vars(first), "scale": next(s for s in scales if s != 1.0)})
    weights = [float(r.travel_weight) for r in reward_cfgs]
    if any(w != 0.0 for w in weights):  # count the wear at all (each env's price is set below)
        first = type(first)(**{**vars(first), "travel_weight": next(w for w in weights if w != 0.0)})
    batched = type(env_cfg)(**{**vars(env_cfg), "num_envs": n * E})
    env = make_env(batched, first, plant_kind=plant_kind, k=k, T=T, L=L, f_s=f_s, f_d=f_d, sim_dt=sim_dt,
                   agent_dt=agent_dt, disturbances=disturbances, base_cls=AgentsValveEnv, seeds=seeds,
                   envs_per_agent=E, **env_kwargs)
    if len(set(scales)) > 1:
        scaling = [t for t in env.transform if isinstance(t, RewardScaling)]
        per_env = torch.tensor(scales, dtype=scaling[0].scale.dtype).repeat_interleave(E)[:, None]
        scaling[0].scale = per_env.clamp_min(1e-6).to(scaling[0].scale.device)
    if len(set(weights)) > 1:
        env.base_env.set_travel_weight(torch.tensor(weights, dtype=torch.float64).repeat_interleave(E))
    return env
