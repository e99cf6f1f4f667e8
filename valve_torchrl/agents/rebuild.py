"""The deployable policy rebuilt from a training checkpoint, without running any code from it.

``policy.pt`` is TorchScript, and loading TorchScript runs its graph. A ``checkpoint.pt`` holds
only tensors and plain containers and is read with ``torch.load(weights_only=True)``; its
``signature`` says how the actor was built, so the same factory (the algorithm's, in
``agents.builder.ACTORS``: DDPG's and TD3's deterministic actor, SAC's ``TanhNormal`` actor)
builds it again, the checkpoint's actor weights are loaded into it, and the export face
(``agents.export.exported_module``, with the signature's head, command map, bounds and
normalisation: ``agents.export.export_face``; and the checkpoint's ``policy_io``, the observation
kind and action map with the residual PI's gains) wraps it exactly as ``policy.pt`` does. Under
``train.keep=first_above`` the weights are the kept actor's (the checkpoint's ``kept`` entry), as
in ``policy.pt``. The result computes what the stage's ``policy.pt`` computes (tested).

``actor_from_signature`` is the one place that maps a signature to an actor; a checkpoint
written before the signature named its algorithm is DDPG's.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from torchrl.data import Bounded, Unbounded

from valve_torchrl.agents.builder import ACTORS
from valve_torchrl.agents.export import ExportedPolicy, export_face, exported_module
from valve_torchrl.checkpoint import CheckpointError, load_checkpoint, require_keys
from valve_torchrl.config import ActorConfig
from valve_torchrl.controllers.policy_io import PolicyIO

__all__ = ["ACTOR_SIGNATURE_KEYS", "actor_from_signature", "load_checkpoint_policy", "policy_from_checkpoint"]

#: What a checkpoint's ``signature`` must hold to rebuild its deployable actor.
ACTOR_SIGNATURE_KEYS = ("observation_shape", "action_shape", "action_low", "action_high", "actor_hidden",
                        "actor_activation", "obs_loc", "obs_scale")
_ACTOR_PREFIX = "actor_network_params."  # DDPGLoss, TD3Loss and SACLoss keep the actor's weights here


def actor_from_signature(signature: dict[str, Any]):
    """A freshly initialised actor and its action spec, built as the signature's run built them."""
    low, high, shape = float(signature["action_low"]), float(signature["action_high"]), tuple(signature["action_shape"])
    if math.isinf(low) and math.isinf(high):  # the author-code reading's unbounded action
        action_spec = Unbounded(shape=shape)
    else:
        action_spec = Bounded(low=low, high=high, shape=shape)
    actor_cfg = ActorConfig(hidden=list(signature["actor_hidden"]), activation=signature["actor_activation"],
                            head=signature.get("actor_head", "tanh"))  # checkpoints before agent.actor.head: tanh
    actor = ACTORS.get(signature.get("algo", "ddpg"))(action_spec, actor_cfg, int(signature["observation_shape"][-1]))
    return actor, action_spec


def policy_from_checkpoint(state: dict[str, Any], path: str | Path = "<checkpoint>") -> ExportedPolicy:
    """The export face of a loaded checkpoint's actor (``agent_dt`` from its config).

    Parameters
    ----------
    state : dict
        What :func:`valve_torchrl.checkpoint.load_checkpoint` returned.
    path : str or Path
        Named in error messages.

    Raises
    ------
    CheckpointError
        A signature without the actor's keys, actor weights that do not fit it, or no
        ``agent.dt`` in the stored config.
    """
    require_keys(state, ("loss",), path)
    signature = state["signature"]
    require_keys(signature, ACTOR_SIGNATURE_KEYS, path, where=" in its signature")
    try:
        actor, action_spec = actor_from_signature(signature)
        kept = (state.get("kept") or {}).get("actor")  # train.keep=first_above: the kept actor, as policy.pt
        weights = kept if kept is not None else {k[len(_ACTOR_PREFIX):]: v for k, v in state["loss"].items()
                                                 if k.startswith(_ACTOR_PREFIX)}
        actor.load_state_dict(weights, strict=True)
    except (RuntimeError, KeyError, ValueError, TypeError, AttributeError) as err:
        raise CheckpointError(f"checkpoint: {path}: its actor weights do not fit its signature "
                              f"({type(err).__name__}: {str(err).strip().splitlines()[0]})") from None
    agent_dt = ((state.get("config") or {}).get("agent") or {}).get("dt")
    if agent_dt is None:
        raise CheckpointError(f"checkpoint: {path} stores no agent.dt in its config, so the policy's sample "
                              "time is unknown")
    valve_cfg = (state.get("config") or {}).get("valve") or {}
    valve = ((bool(valve_cfg["clip"]), str(valve_cfg["boundary"]))
             if "clip" in valve_cfg and "boundary" in valve_cfg else None)  # as the stage's policy.pt declares it
    try:  # checkpoints from before obs= and action= hold none: the paper's
        io = PolicyIO.from_dict(state.get("policy_io"))
        return exported_module(actor, action_spec=action_spec, agent_dt=float(agent_dt),
                               **export_face(signature, io, valve))
    except (TypeError, ValueError) as err:  # ConfigError too: an action kind its command map cannot carry
        raise CheckpointError(f"checkpoint: {path}: its policy_io entry cannot be used ({err})") from None


def load_checkpoint_policy(path: str | Path) -> ExportedPolicy:
    """``policy=checkpoint.pt``: read with ``weights_only=True`` and rebuilt (never executed)."""
    return policy_from_checkpoint(load_checkpoint(path), path)
