"""CAPS: temporal and spatial smoothness terms for the actor loss (Mysore et al. 2021).

"Regularizing action policies for smooth control with reinforcement learning" (ICRA 2021) adds
two terms to the policy objective, ``J_CAPS = J_pi - lambda_T L_T - lambda_S L_S``, with

- ``L_T = D(pi(s_t), pi(s_{t+1}))``: the action should change little from one step to the next;
- ``L_S = D(pi(s), pi(s~))``, ``s~ ~ N(s, sigma_S^2 I)``: similar states map to similar actions;

and ``D`` the Euclidean distance. Here the actor *loss* is minimised, so the terms are added to
it, each a batch mean of per-sample Euclidean norms:

    loss_caps_temporal = lambda_t * mean_i || pi(s_i) - pi(s'_i) ||_2
    loss_caps_spatial  = lambda_s * mean_i || pi(s_i) - pi(s_i + sigma_s eps_i) ||_2,  eps_i ~ N(0, I)

Choices (ours, documented in the README):

- ``pi`` is the actor's **deterministic** action in half-travel units, ``[-1, 1]`` for the valve's
  travel (``1`` = 50 % of travel; the affine map's own units, the identity map's % divided by 50):
  the DDPG/TD3 actor itself, SAC's deterministic mode (the TanhNormal's tanh of the mean), which
  is what ``policy.pt`` runs;
- ``s_t, s_{t+1}`` are the replay batch's ``observation`` and ``("next", "observation")``: the
  transition's own next state (at a terminal step, the terminal observation, as stored);
- ``s~`` is drawn in the **normalised** observation space the actor sees (``env.obs_loc``,
  ``env.obs_scale``: ``sigma_s = 0.04`` is 1 flow unit on ``y`` and ``e`` and 40 flow-seconds on
  ``int e``; under ``env.obs_norm=false`` the actor sees raw units, and so does ``sigma_s``), from the global torch generator (checkpointed, so a resumed run draws the same);
- both evaluations of each term carry the gradient to the actor's parameters (the critic is not
  involved).

A weight of 0 leaves its term out of the graph (and draws no noise); both 0, the agent builder
adds no CAPS at all, so the loss is today's, bit for bit.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type

from valve_torchrl.config import CAPSConfig

__all__ = ["CAPS_LOSS_NAMES", "CAPS_PERTURBED_KEY", "CAPSRegularizer", "DeterministicAction", "caps_enabled",
           "make_caps"]

#: The loss outputs of the two terms (logged like the algorithms' losses).
CAPS_LOSS_NAMES = ("loss_caps_temporal", "loss_caps_spatial")
#: A batch entry holding the spatial term's perturbed observations ``s + sigma_s eps``: N stacked
#: agents (``agents.stacking``) draw each agent's from its own stream, outside the loss.
CAPS_PERTURBED_KEY = "caps_perturbed_observation"


def caps_enabled(cfg: CAPSConfig) -> bool:
    """Whether any CAPS term is on (a positive weight)."""
    return cfg.lambda_t > 0 or cfg.lambda_s > 0


class CAPSRegularizer(nn.Module):
    """The CAPS terms of a deterministic policy on a replay batch.

    Parameters
    ----------
    policy : callable
        ``observation (B, obs_dim) -> action (B, act_dim)``: the actor's deterministic action
        (it holds the actor's live parameters, so the gradient reaches them).
    lambda_t, lambda_s : float
        Weights of the temporal and spatial terms (>= 0; 0 leaves a term out).
    sigma_s : float
        Standard deviation of the spatial perturbation, normalised observation units.
    action_scale : float
        Action units per half of the valve's travel (``agents.ddpg.action_span / 2``): 1 under
        ``env.command_map=affine``, 50 under ``identity`` (the action in %); the distances are
        taken in half-travel units, so one ``lambda`` means the same under either map.
    agent_dim : bool
        The batch is ``(N, B)``, N stacked agents: each term is the mean over each agent's own
        ``B`` samples, ``(N,)`` (the same reduction of the same rows as one agent's scalar).
    """

    def __init__(self, policy, lambda_t: float, lambda_s: float, sigma_s: float, action_scale: float = 1.0,
                 agent_dim: bool = False):
        super().__init__()
        self.policy = policy
        self.lambda_t, self.lambda_s, self.sigma_s = float(lambda_t), float(lambda_s), float(sigma_s)
        self.action_scale = float(action_scale)
        self.agent_dim = bool(agent_dim)

    @property
    def loss_names(self) -> tuple[str, ...]:
        """The outputs it adds, in order: the temporal term, then the spatial one, each if on."""
        return tuple(name for name, lam in zip(CAPS_LOSS_NAMES, (self.lambda_t, self.lambda_s), strict=True)
                     if lam > 0)

    def forward(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        """``{"loss_caps_temporal": ..., "loss_caps_spatial": ...}`` (the terms that are on), scalars
        (``(N,)`` with ``agent_dim``). The perturbed observations are the batch's
        ``CAPS_PERTURBED_KEY`` if it holds them, else drawn here from the global generator."""
        obs = batch.get("observation")
        action = self._action(obs)
        out = {}
        if self.lambda_t > 0:
            next_action = self._action(batch.get(("next", "observation")))
            out["loss_caps_temporal"] = self.lambda_t * self._mean(torch.linalg.vector_norm(action - next_action, dim=-1))
        if self.lambda_s > 0:
            perturbed = batch.get(CAPS_PERTURBED_KEY, None)
            if perturbed is None:
                perturbed = self.perturb(obs)
            out["loss_caps_spatial"] = self.lambda_s * self._mean(torch.linalg.vector_norm(
                action - self._action(perturbed), dim=-1))
        return out

    def perturb(self, obs: torch.Tensor) -> torch.Tensor:
        """``s~ = s + sigma_s eps``, ``eps ~ N(0, I)`` from the global generator."""
        return obs + self.sigma_s * torch.randn_like(obs)

    def _mean(self, norms: torch.Tensor) -> torch.Tensor:
        return norms.mean(-1) if self.agent_dim else norms.mean()

    def _action(self, obs: torch.Tensor) -> torch.Tensor:
        """The policy's action in half-travel units (unchanged under the affine map: no op in the graph)."""
        action = self.policy(obs)
        return action if self.action_scale == 1.0 else action / self.action_scale


class DeterministicAction(nn.Module):
    """``observation -> action`` of a TorchRL actor in its deterministic mode (``ExplorationType.DETERMINISTIC``).

    For a deterministic actor (DDPG, TD3) that is its output; for SAC's ``ProbabilisticActor``
    the ``TanhNormal``'s ``deterministic_sample`` (tanh of the mean, in the spec's bounds), as
    TorchRL defines it. It runs the actor's own modules, so the gradient reaches its parameters.
    """

    def __init__(self, actor, in_key: str = "observation", out_key: str = "action"):
        super().__init__()
        self.actor, self.in_key, self.out_key = actor, in_key, out_key

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        td = TensorDict({self.in_key: observation}, batch_size=observation.shape[:-1])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.actor(td).get(self.out_key)


def make_caps(policy, cfg: CAPSConfig, action_scale: float = 1.0, agent_dim: bool = False) -> CAPSRegularizer | None:
    """The CAPS terms of ``agent.caps`` for ``policy``, or ``None`` when both weights are 0."""
    if not caps_enabled(cfg):
        return None
    return CAPSRegularizer(policy, cfg.lambda_t, cfg.lambda_s, cfg.sigma_s, action_scale=action_scale,
                           agent_dim=agent_dim)
