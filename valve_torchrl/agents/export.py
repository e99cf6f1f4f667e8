"""``policy.pt``: the trained actor as a deployable TorchScript controller (SPEC section 5).

The module maps a ``(..., 3)`` float tensor ``(y, e, int e)`` in physical units to the valve
command in % ``(..., 1)``, with the observation normalisation and the action scaling inside, so a
user needs nothing of this package to run it. It stores the agent's sample time as ``agent_dt``
and declares what it was trained with, as module attributes the evaluation reads
(``controllers.policy``):

- ``head``: ``tanh`` (the output tanh scaled to the action bounds) or ``linear`` (no output
  nonlinearity; the action is clipped to the bounds, as the env clips it, a no-op when unbounded);
- ``command_map``: ``affine`` (``u = 50 (a + 1)``) or ``identity`` (``u = a``, the action in %);
- ``obs_norm``: whether ``loc``/``scale`` normalise the observation (false: they are 0 and 1);
- ``error_integral``: ``continuous`` or ``euler``, the ``int e`` the policy must be fed;
- ``valve_clip`` (bool) and ``valve_boundary`` (``stick`` or ``zero``): the valve it was trained on
  (files from before they were declared have neither). The evaluation may read a policy on another
  valve (the reading study reads the author's policies clipped, on purpose); it says so in its log
  (``controllers.policy.valve_mismatch``).

Files written before these attributes existed are the paper's reading: ``tanh``, ``affine``,
normalised, ``continuous`` (``controllers.policy.declared``).

With another ``obs=`` or ``action=`` it also declares them (``controllers.policy_io``: ``obs_kind``,
``obs_keys``, ``obs_k``, ``action_*``): its input is ``(..., width)``, the entries ``obs_keys`` in
order, and its output ``p = gain (a + shift)`` % is the action map's first part
(``controllers.actions``): for ``action=absolute`` the command itself, through the command map
(``affine``: ``gain, shift = 50, 1``; ``identity``: ``1, 0``); the command's increment
(``incremental``) or the residual added to the declared PI (``residual_pi``) otherwise, with
``gain, shift = delta_max, 0`` on the affine map's action in [-1, 1]. Files without these
attributes are the paper's ``(y, e, int e)`` absolute policy.

Every algorithm exports its actor's deterministic action through the same face: DDPG's and
TD3's actor is deterministic (MLP, then the ``tanh`` or ``linear`` head); SAC's
``ProbabilisticActor`` (``tanh`` head only) exports its deterministic mode, the ``TanhNormal``'s
``deterministic_sample``: the ``loc`` half of the MLP's output through TorchRL's safe tanh
(``tanh`` clamped to ``1 - 1e-6`` in float32, ``tanh_limit``), then mapped to the bounds
(``deterministic_body``).
"""

from __future__ import annotations

import copy
import warnings
from io import BytesIO
from pathlib import Path

import torch
from torch import nn

from valve_torchrl.controllers.policy_io import PolicyIO
from valve_torchrl.envs.commands import check_action_map
from valve_torchrl.io import atomic_write_bytes

__all__ = ["ExportedPolicy", "deterministic_body", "export_face", "export_policy", "exported_module"]

#: What a checkpoint signature written before the author-code reading implied.
_FACE_DEFAULTS = {"actor_head": "tanh", "command_map": "affine", "obs_norm": True, "error_integral": "continuous"}


def export_face(signature: dict, io: PolicyIO | None = None, valve: tuple[bool, str] | None = None) -> dict:
    """The export face's keywords (``loc``, ``scale``, ``bounds``, the declarations and ``io``) from a
    training signature (``training.stage.network_signature``), the run's ``PolicyIO`` (default: the
    paper's) and its valve ``(valve.clip, valve.boundary)`` (None: not declared), for
    :func:`exported_module`."""
    sig = {**_FACE_DEFAULTS, **signature}
    return {"loc": sig["obs_loc"], "scale": sig["obs_scale"], "bounds": (float(sig["action_low"]), float(sig["action_high"])),
            "head": sig["actor_head"], "command_map": sig["command_map"], "obs_norm": bool(sig["obs_norm"]),
            "error_integral": sig["error_integral"], "io": io or PolicyIO(), "valve": valve}


class ExportedPolicy(nn.Module):
    """``p = gain (a + shift)``, ``a = head(mlp((obs - loc) / scale))`` (module docstring); the
    paper's reading is ``u = 50 (a + 1)``, ``a = low + (high - low) (tanh(mlp((obs - loc) / scale)) + 1) / 2``.

    ``gain, shift`` follow the action kind and the command map (module docstring); ``io``'s
    attributes are set on the module (TorchScript keeps them).

    ``tanh_limit < 1`` clamps the ``tanh`` head to ``[-tanh_limit, tanh_limit]`` (SAC's safe tanh).
    """

    def __init__(self, mlp: nn.Sequential, loc, scale, low, high, agent_dt: float, head: str = "tanh",
                 command_map: str = "affine", obs_norm: bool = True, error_integral: str = "continuous",
                 io: PolicyIO | None = None, tanh_limit: float = 1.0, valve: tuple[bool, str] | None = None):
        super().__init__()
        io = io or PolicyIO()
        self.mlp = mlp
        self.register_buffer("loc", torch.as_tensor(loc, dtype=torch.float32).clone())
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32).clone())
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32).reshape(-1).clone())
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32).reshape(-1).clone())
        self.agent_dt = float(agent_dt)  # s; TorchScript keeps it as a module attribute
        self.head = str(head)
        self.command_map = str(command_map)
        self.obs_norm = bool(obs_norm)
        self.error_integral = str(error_integral)
        self.tanh_limit = float(tanh_limit)
        check_action_map(io.action_kind, self.command_map)
        if io.action_kind == "absolute":  # the command map: u = 50 (a + 1), or u = a
            self.u_gain, self.u_shift = (50.0, 1.0) if self.command_map == "affine" else (1.0, 0.0)
        else:  # % per action unit, action units
            amap = io.action_map()
            self.u_gain, self.u_shift = float(amap.gain), float(amap.shift)
        for name, value in io.attributes().items():
            setattr(self, name, value)
        if valve is not None:  # the valve trained on (module docstring); undeclared: no attribute
            self.valve_clip, self.valve_boundary = bool(valve[0]), str(valve[1])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        a = self.mlp((obs - self.loc) / self.scale)
        if self.head == "tanh":
            a = torch.tanh(a)
            if self.tanh_limit < 1.0:
                a = a.clamp(-self.tanh_limit, self.tanh_limit)
            a = self.low + (self.high - self.low) * (a + 1.0) / 2.0
        else:
            a = torch.clamp(a, self.low, self.high)  # the env's clip to a bounded spec
        return self.u_gain * (a + self.u_shift)


class _Loc(nn.Module):
    """The first ``n`` outputs: the ``loc`` half of ``NormalParamExtractor``'s input (its ``chunk(2, -1)``)."""

    def __init__(self, n: int):
        super().__init__()
        self.n = int(n)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[..., : self.n]


def deterministic_body(actor) -> tuple[list[nn.Module], float]:
    """The layers of the actor's deterministic path before its output head, and the tanh's limit.

    A ``ProbabilisticActor`` (SAC: MLP, ``NormalParamExtractor``, ``TanhNormal`` without
    ``tanh_loc``) gives its MLP and the ``loc`` half of its output, with the safe tanh's limit;
    any other actor (DDPG, TD3: ``TensorDictModule(MLP)``, then the tanh or linear head) its MLP, limit 1.
    """
    from torchrl.modules import ProbabilisticActor

    if isinstance(actor, ProbabilisticActor):
        mlp, extractor = actor[0].module  # TensorDictModule(Sequential(MLP, NormalParamExtractor))
        del extractor  # its scale is not part of the deterministic action
        n_out = mlp[-1].out_features
        return [*mlp, _Loc(n_out // 2)], 1.0 - torch.finfo(torch.float32).resolution
    return list(actor[0].module), 1.0  # TensorDictModule(MLP) before the output head


def exported_module(actor, loc, scale, action_spec, agent_dt: float, io: PolicyIO | None = None, *,
                    head: str = "tanh", command_map: str = "affine", obs_norm: bool = True,
                    error_integral: str = "continuous", bounds: tuple[float, float] | None = None,
                    valve: tuple[bool, str] | None = None) -> ExportedPolicy:
    """A detached copy of the actor's deterministic path behind the export face (a plain, scriptable module).

    ``loc`` and ``scale`` are the observation's full normalisation (``PolicyIO.norm``, or the
    identity); ``io`` (default: the paper's) is declared on the module. ``bounds`` are the action
    bounds to clamp or scale to (``envs.commands.CommandMap.export_bounds``; ``-inf, inf`` for an
    unbounded spec); None reads them from the bounded ``action_spec``. ``valve``: the
    ``(valve.clip, valve.boundary)`` trained on, declared on the module (None: not declared).
    """
    layers, tanh_limit = deterministic_body(actor)
    if tanh_limit < 1.0 and head != "tanh":
        raise ValueError(f"a TanhNormal actor (algo=sac) exports through the tanh head only, got head={head!r}")
    plain = nn.Sequential(*(copy.deepcopy(layer) for layer in layers)).cpu().eval()
    for p in plain.parameters():
        p.requires_grad_(False)
    low, high = (action_spec.space.low, action_spec.space.high) if bounds is None else bounds
    return ExportedPolicy(plain, loc, scale, low, high, agent_dt, head=head, command_map=command_map,
                          obs_norm=obs_norm, error_integral=error_integral, io=io, tanh_limit=tanh_limit,
                          valve=valve)


def export_policy(actor, loc, scale, action_spec, agent_dt: float, path: str | Path, io: PolicyIO | None = None,
                  **declared) -> Path:
    """Script the actor and write ``policy.pt`` atomically, declaring ``io`` (default: the paper's) and
    ``declared`` (see :func:`exported_module`)."""
    with warnings.catch_warnings():
        # torch 2.13 deprecates TorchScript for torch.export; SPEC's policy.pt is TorchScript.
        warnings.filterwarnings("ignore", message=".*torch.jit.*deprecated", category=DeprecationWarning)
        scripted = torch.jit.script(exported_module(actor, loc, scale, action_spec, agent_dt, io, **declared))
        buf = BytesIO()
        torch.jit.save(scripted, buf)
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)
