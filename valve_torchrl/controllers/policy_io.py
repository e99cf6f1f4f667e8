"""``PolicyIO``: a policy's declared input and output, from the config to ``policy.pt`` and back.

A policy is trained on one observation kind (``obs=``, ``controllers.observation``) and one action
map (``action=``, ``controllers.actions``). ``PolicyIO`` is that pair as plain values: the training
env builds its observer and action map from it, the checkpoint stores it, ``policy.pt`` carries it
as module attributes, and the evaluation rebuilds the same observer and map from those attributes.

``policy.pt``'s attributes (TorchScript keeps them; a file without them is a paper policy, as
every ``policy.pt`` written before ``obs=`` and ``action=`` existed):

- ``obs_kind`` (str), ``obs_keys`` (list of str, the observation's entries in order), ``obs_k``
  (int, the history's pairs; 0 for the other kinds);
- ``action_kind`` (str), ``action_delta_max`` (float, % per agent step; 0 for ``absolute``),
  ``action_Kp``, ``action_Ki`` (floats, the residual's PI gains; 0 for the other kinds);
- ``agent_dt`` (float, s), as before.

Names, not ``_target_`` paths, travel in these files: a deployed policy should not name this
package's module layout, and the registries (``OBSERVATIONS``, ``ACTIONS``) map them to code.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from valve_torchrl.config import ActionConfig, ObsConfig, PlantConfig
from valve_torchrl.controllers.actions import ACTIONS, ActionMap, make_action_map
from valve_torchrl.controllers.observation import OBSERVATIONS, Observer, make_observer
from valve_torchrl.controllers.tuning import plant_foptd, simc_pi
from valve_torchrl.registry import ConfigError

__all__ = ["ATTRIBUTES", "LEGACY_SIGNATURE", "PolicyIO", "policy_io"]

#: ``policy.pt`` attribute -> the ``PolicyIO`` field it holds.
ATTRIBUTES = {"obs_kind": "obs_kind", "obs_k": "obs_k", "action_kind": "action_kind",
              "action_delta_max": "delta_max", "action_Kp": "Kp", "action_Ki": "Ki"}


@dataclass(frozen=True)
class PolicyIO:
    """An observation kind and an action map, as plain values (see the module doc).

    Attributes
    ----------
    obs_kind : str
        A name of ``controllers.observation.OBSERVATIONS``.
    obs_k : int
        Pairs ``(y, u)`` of history (``history``; 0 otherwise).
    action_kind : str
        A name of ``controllers.actions.ACTIONS``.
    delta_max : float
        % of travel per agent step (``incremental``, ``residual_pi``; 0 for ``absolute``).
    Kp, Ki : float
        The residual's PI gains, % per flow unit and % per flow unit per s (0 otherwise).
    """

    obs_kind: str = "paper"
    obs_k: int = 0
    action_kind: str = "absolute"
    delta_max: float = 0.0
    Kp: float = 0.0
    Ki: float = 0.0

    def __post_init__(self):
        self.observer()  # refuse unknown kinds and bad parameters at once
        self.action_map()

    # --------------------------------------------------------------------- runtime parts
    def observer(self) -> Observer:
        """A fresh observer of the kind (its own memory)."""
        return make_observer(self.obs_kind, self.obs_k if self.obs_kind == "history" else None)

    def action_map(self) -> ActionMap:
        """A fresh action map of the kind (its own memory)."""
        if self.action_kind == "absolute":
            return make_action_map(self.action_kind)
        return make_action_map(self.action_kind, self.delta_max,
                               self.Kp if self.action_kind == "residual_pi" else None,
                               self.Ki if self.action_kind == "residual_pi" else None)

    @property
    def keys(self) -> tuple[str, ...]:
        return self.observer().keys

    @property
    def width(self) -> int:
        return len(self.keys)

    @property
    def stateful(self) -> bool:
        """Whether the policy's loop keeps memory from one instant to the next."""
        return self.observer().has_memory or self.action_map().has_memory

    def norm(self, loc, scale) -> tuple[list[float], list[float]]:
        """The observation's full ``(loc, scale)`` from the base ``env.obs_loc``, ``env.obs_scale``."""
        return self.observer().norm(loc, scale)

    # ------------------------------------------------------------------ files
    def attributes(self) -> dict[str, Any]:
        """The ``policy.pt`` attributes (module doc)."""
        out = {attr: getattr(self, field) for attr, field in ATTRIBUTES.items()}
        out["obs_keys"] = list(self.keys)
        return out

    @classmethod
    def from_attributes(cls, module: Any) -> PolicyIO:
        """The declared ``PolicyIO`` of a policy module; a module that declares none is a paper policy.

        Raises
        ------
        ConfigError
            An unknown kind, bad parameters, or ``obs_keys`` that are not those of the kind.
        """
        if getattr(module, "obs_kind", None) is None:
            return cls()
        values = {field: getattr(module, attr) for attr, field in ATTRIBUTES.items() if hasattr(module, attr)}
        k = values.get("obs_k")
        if k is not None and (isinstance(k, bool) or not math.isfinite(float(k)) or float(k) != int(k)):
            # int() would truncate 2.5 to 2 pairs, and raise a bare error on nan or inf
            raise ConfigError(f"obs_k: the policy declares {k!r}, which is not a whole number of (y, u) pairs")
        io = cls(**{k: (str(v) if k.endswith("kind") else int(v) if k == "obs_k" else float(v))
                    for k, v in values.items()})
        declared = getattr(module, "obs_keys", None)
        if declared is not None and tuple(declared) != io.keys:
            raise ConfigError(f"obs_keys: the policy declares {list(declared)}, but obs_kind={io.obs_kind!r} "
                              f"(obs_k={io.obs_k}) observes {list(io.keys)}")
        return io

    def as_dict(self) -> dict[str, Any]:
        """Plain values, for a checkpoint (``weights_only`` loads them)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any] | None) -> PolicyIO:
        """From :meth:`as_dict`; ``None`` (a checkpoint from before ``obs=``/``action=``): the paper's."""
        return cls() if values is None else cls(**values)

    def signature(self) -> dict[str, Any]:
        """What a checkpoint must match to be loaded into a run with this IO.

        The PI's gains are left out: they follow each curriculum stage's plant (its delay), and a
        stage warm-starts from the previous one's checkpoint by design.
        """
        return {"obs_kind": self.obs_kind, "obs_k": self.obs_k, "action_kind": self.action_kind,
                "action_delta_max": self.delta_max}


#: Signature values of checkpoints written before ``obs=`` and ``action=`` (paper, absolute).
LEGACY_SIGNATURE = PolicyIO().signature()


def policy_io(obs: ObsConfig, action: ActionConfig, plant: PlantConfig) -> PolicyIO:
    """The ``PolicyIO`` of an ``obs=`` and an ``action=`` config on a plant.

    ``residual_pi``'s PI is SIMC-tuned (``controllers.tuning.simc_pi``) at ``action.tau_c`` from
    the plant's FOPTD model (``plant_foptd``: its own for ``foptd``, the half rule for the others);
    ``tau_c: null`` takes SIMC's tight ``tau_c = L``.

    Raises
    ------
    ConfigError
        An unknown kind, or a key that does not apply to it or is out of range (naming the key).
    """
    OBSERVATIONS.check(obs.kind)
    ACTIONS.check(action.kind)
    if obs.kind != "history" and obs.k is not None:
        raise ConfigError(f"obs.k applies to obs=history only, got obs.k={obs.k!r} with obs={obs.kind}")
    if action.kind == "absolute" and action.delta_max is not None:
        raise ConfigError(f"action.delta_max applies to action=incremental|residual_pi only, got "
                          f"{action.delta_max!r} with action=absolute")
    if action.kind != "residual_pi" and action.tau_c is not None:
        raise ConfigError(f"action.tau_c applies to action=residual_pi only, got {action.tau_c!r} "
                          f"with action={action.kind}")
    Kp = Ki = 0.0
    if action.kind == "residual_pi":
        model = plant_foptd(plant.kind, plant.k, plant.T, plant.L)
        Kp, Ki, _ = simc_pi(model.k, model.T, model.L, model.L if action.tau_c is None else action.tau_c,
                            key="action.tau_c")
    delta_max = 0.0 if action.kind == "absolute" else action.delta_max
    if action.kind != "absolute" and delta_max is None:
        raise ConfigError(f"action.delta_max must be > 0 (% of travel per agent step) for action={action.kind}, "
                          "got None")
    return PolicyIO(obs_kind=obs.kind, obs_k=obs.k if obs.kind == "history" else 0, action_kind=action.kind, delta_max=float(delta_max), Kp=Kp, Ki=Ki)
