"""A trained RL policy behind the loop's controller face (``controller=ddpg policy=PATH``).

``policy.pt`` is a TorchScript module mapping ``(y, e, int e)`` in physical units, shape
``(..., 3)``, to the valve command in %, shape ``(..., 1)`` (SPEC section 5). The loop feeds it
exactly what the training env observed: ``e`` against the reference the controller sees, and the
error integral run every simulator step (``ERROR_INTEGRATOR``), sampled every ``dt``; or, for a
policy that declares ``error_integral = "euler"`` (trained under ``env.error_integral=euler``,
the author's Discrete-Time Integrator), the forward-Euler sum ``dt * sum_{j<k} e[j]`` of the
errors at its sample instants (``EulerPolicyController``). ``policy_controller`` picks the one
the file declares (``declared``: what a file says, or the paper's reading for older files).

A policy trained with another ``obs=`` or ``action=`` declares them as module attributes
(``controllers.policy_io``: ``obs_kind``, ``obs_keys``, ``obs_k``, ``action_kind``,
``action_delta_max``, ``action_Kp``, ``action_Ki``). Its input is then ``(..., width)``, the
declared keys in order, and its output the policy's part of the command in % (the increment, or
the residual on top of the PI); ``PolicyController`` builds that input with the same ``Observer``
as the training env, and makes the command with the same ``ActionMap``. A file without the
attributes (every ``policy.pt`` written before them) is the paper's ``(..., 3)`` absolute policy.

**Trust.** A TorchScript file is code: loading it runs its graph, so load only ``policy.pt``
files you trust. ``policy=`` also takes a training ``checkpoint.pt`` (any file named
``checkpoint*.pt`` or ``*.ckpt``): it is read with ``torch.load(weights_only=True)``, which only
rebuilds tensors and plain containers, and the policy is rebuilt from the checkpoint's signature
by this package's own actor factory. Such a file is never executed, whatever it holds.
"""

from __future__ import annotations

import warnings
import zipfile
from pathlib import Path

import torch

from valve_torchrl.controllers.base import ERROR_INTEGRATOR
from valve_torchrl.controllers.policy_io import PolicyIO
from valve_torchrl.plant.loop import Controller
from valve_torchrl.registry import ConfigError

__all__ = ["OBS_DIM", "EulerPolicyController", "MissingPolicyError", "PolicyController", "PolicyError", "declared",
           "declared_io", "is_checkpoint_name", "load_policy", "policy_controller", "valve_mismatch"]

#: What a ``policy.pt`` declares (``agents.export``), and what a file without the attribute means.
DECLARATIONS = {"head": "tanh", "command_map": "affine", "obs_norm": True, "error_integral": "continuous"}

OBS_DIM = 3  # (y, e, int e): what the loop feeds a paper policy (SPEC section 5)


class PolicyError(ValueError):
    """A policy file that cannot be used: unreadable, or with the wrong input or output shape."""


class MissingPolicyError(PolicyError, FileNotFoundError):
    """No policy file at the path given (or none given)."""


def is_checkpoint_name(path: str | Path) -> bool:
    """Whether ``policy=path`` names a training checkpoint (read as weights, never run as code)."""
    p = Path(path)
    return p.suffix == ".ckpt" or (p.suffix == ".pt" and p.stem.startswith("checkpoint"))


def load_policy(path: str | Path | None) -> torch.nn.Module:
    """Load ``policy.pt`` (TorchScript) or a ``checkpoint.pt``; a clear error otherwise.

    Parameters
    ----------
    path : str or Path
        A TorchScript ``policy.pt`` (trusted code), or a training checkpoint named
        ``checkpoint*.pt`` / ``*.ckpt`` (weights only, safe with any file).

    Returns
    -------
    torch.nn.Module
        Maps ``(..., width)`` observations in physical units (``(..., 3)`` for a paper policy) to
        ``(..., 1)`` valve %, and carries ``agent_dt`` (s) and its declared ``PolicyIO``
        attributes (if any) as attributes.

    Raises
    ------
    MissingPolicyError
        No path, or no file there.
    PolicyError
        An unreadable TorchScript file, a policy whose declared observation or action is unknown
        or inconsistent, or whose input or output shape does not fit the loop (the message names
        the file and both shapes).
    valve_torchrl.checkpoint.CheckpointError
        A checkpoint that is corrupt or carries no usable signature.
    """
    if path is None:
        raise MissingPolicyError("policy: controller=ddpg needs policy=PATH to a policy.pt or a checkpoint.pt")
    path = Path(path)
    if not path.is_file():
        raise MissingPolicyError(f"policy: no policy file at {path}")
    if is_checkpoint_name(path):
        # The one reach of this layer upward: only the agents layer knows how to rebuild an actor
        # from a checkpoint's signature. When controller options are instantiated by _target_,
        # the ddpg option can point at agents.rebuild directly and this import can go.
        from valve_torchrl.agents.rebuild import load_checkpoint_policy

        module = load_checkpoint_policy(path)
    else:
        module = _load_torchscript(path)
    _check_shapes(module, path)
    return module


def _load_torchscript(path: Path) -> torch.jit.ScriptModule:
    try:
        with warnings.catch_warnings():
            # torch 2.13 deprecates TorchScript for torch.export; SPEC's policy.pt is TorchScript.
            warnings.filterwarnings("ignore", message=".*torch.jit.load.*deprecated", category=DeprecationWarning)
            return torch.jit.load(str(path), map_location="cpu")
    except Exception as err:  # corrupt or truncated archives raise RuntimeError, ValueError, OSError, ...
        hint = ""
        if _is_torch_save_archive(path):
            hint = " It is a torch.save archive: a training checkpoint is read by name, as checkpoint*.pt or *.ckpt."
        raise PolicyError(f"policy: {path} is not a readable TorchScript policy "
                          f"({type(err).__name__}: {_first_line(err)}).{hint}") from None


def _is_torch_save_archive(path: Path) -> bool:
    """A zip with ``data.pkl`` and no TorchScript ``code/`` (inspects names only, runs nothing)."""
    try:
        names = zipfile.ZipFile(path).namelist()
    except (zipfile.BadZipFile, OSError):
        return False
    return any(n.endswith("/data.pkl") for n in names) and not any("/code/" in n for n in names)


def _declared_input_dim(module: torch.nn.Module) -> int | None:
    """The width of the policy's input, read from its first matrix (``(out, in)``), if any."""
    for p in module.parameters():
        if p.dim() == 2:
            return int(p.shape[1])
    return None


def declared_io(module: torch.nn.Module, path: str | Path = "<policy>") -> PolicyIO:
    """The observation and action a policy module declares (none declared: the paper's).

    Raises
    ------
    PolicyError
        An unknown kind, bad parameters, or keys that do not match the kind (naming the file).
    """
    try:
        return PolicyIO.from_attributes(module)
    except (ConfigError, TypeError, ValueError) as err:
        raise PolicyError(f"policy: {path} declares an observation or action this package cannot build: {err}") from None


def _check_shapes(module: torch.nn.Module, path: Path) -> None:
    """Refuse a policy whose input or output does not fit ``(..., width) -> (..., 1)``."""
    io = declared_io(module, path)
    width = io.width
    feeds = f"(..., {width}) = ({', '.join(io.keys)})"
    try:
        with torch.no_grad():
            probe = module(torch.zeros(1, width))
    except Exception as err:
        n_in = _declared_input_dim(module)
        if n_in is not None and n_in != width:
            raise PolicyError(f"policy: {path} takes inputs of shape (..., {n_in}), but this loop feeds {feeds}") from None
        raise PolicyError(f"policy: {path} cannot take inputs of shape (1, {width}), what this loop feeds "
                          f"({feeds}): {type(err).__name__}: {_last_line(err)}") from None
    if tuple(probe.shape) != (1, 1):
        raise PolicyError(f"policy: {path} maps inputs of shape (1, {width}) to {tuple(probe.shape)}; "
                          "this loop needs (1, 1), one valve command in %")


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else ""


def _last_line(err: BaseException) -> str:
    """TorchScript puts the interpreter's traceback first and the error itself last."""
    text = str(err).strip()
    return text.splitlines()[-1] if text else ""


def declared(module: torch.nn.Module) -> dict:
    """What a policy module declares it was trained with (``DECLARATIONS``; older files: the defaults)."""
    return {k: getattr(module, k, default) for k, default in DECLARATIONS.items()}


def valve_mismatch(controller: Controller, clip: bool, boundary: str) -> str | None:
    """What differs between the valve a policy controller's file declares it was trained on and the
    valve ``(clip, boundary)`` it is about to run (``agents.export``: ``valve_clip``, ``valve_boundary``);
    None when they agree, when the controller runs no policy file, or the file declares no valve."""
    module = getattr(controller, "module", None)
    if module is None or not hasattr(module, "valve_clip"):
        return None
    trained = (bool(module.valve_clip), str(module.valve_boundary))
    if trained == (bool(clip), str(boundary)):
        return None
    return (f"the policy was trained on the valve with valve.clip={trained[0]} valve.boundary={trained[1]}, "
            f"and runs here on valve.clip={bool(clip)} valve.boundary={boundary}")


def policy_controller(module: torch.nn.Module, dt: float | None = None) -> Controller:
    """The controller that feeds ``module`` the error integral it declares (``error_integral``)."""
    kind = declared(module)["error_integral"]
    if kind == "euler":
        return EulerPolicyController(module, dt)
    if kind != "continuous":
        raise PolicyError(f"policy: the file declares error_integral = {kind!r}; this loop feeds 'continuous' or 'euler'")
    return PolicyController(module, dt)


class PolicyController(Controller):
    """Evaluates a policy module at its sample instants; the command is held in between.

    The module's declared ``PolicyIO`` (none: the paper's) gives the observation, built by the
    training env's ``Observer``, and the ``ActionMap`` from its output to the command. A kind
    with memory (a previous command, a history, an incremental action) starts at rest at each
    reset of the loop and makes the controller ``stateful_output``; one that reads the valve
    position makes it ``measures_valve`` (``plant.loop.Controller``).
    """

    prefilter = ERROR_INTEGRATOR

    def __init__(self, module: torch.nn.Module, dt: float | None = None):
        self.module = module
        stored = getattr(module, "agent_dt", None)
        if dt is None and stored is None:
            raise ValueError("controller.dt: the policy file stores no sample time; set controller.dt")
        self.dt = float(dt if dt is not None else stored)
        self._device = None
        self.io = declared_io(module)
        self.observer, self.action_map = self.io.observer(), self.io.action_map()
        if stored is not None and self.dt != float(stored) and (self.observer.has_memory or self.action_map.has_memory):
            # Its memory is per agent step (the past samples' spacing, an increment of % a step):
            # another sample time would feed it another observation and another action than trained
            raise ValueError(f"controller.dt = {self.dt:g} s: the policy (obs={self.io.obs_kind}, "
                             f"action={self.io.action_kind}) was trained at agent_dt = {float(stored):g} s and "
                             "remembers per step; leave controller.dt unset, or set it to the policy's agent_dt")
        self.stateful_output = self.observer.has_memory or self.action_map.has_memory
        self.measures_valve = self.observer.measures_valve
        self._paper = self.io == PolicyIO()  # the paper's policy: today's two lines, unchanged
        self._u_rest: torch.Tensor | None = None

    def initial_state(self, r0, y0, u0):
        self._u_rest = u0.clone()  # the memory fills at the first instant, from the flow seen there
        return torch.zeros(r0.shape[0], 1, dtype=r0.dtype, device=r0.device)

    def _to(self, device) -> None:
        if self._device != device:
            self.module = self.module.to(device)
            self._device = device

    def output(self, c, r_seen, y_meas, x=None):
        self._to(r_seen.device)
        return self._act(y_meas, r_seen - y_meas, c[..., 0], x, r_seen.dtype)

    def _act(self, y_meas, e, int_e, x, dtype) -> torch.Tensor:
        """The command at an instant from the seen flow, error and error integral (and valve position)."""
        if self._paper:
            obs = torch.stack([y_meas, e, int_e], -1).to(torch.float32)
            with torch.no_grad():
                u = self.module(obs)[..., 0]
            return u.to(dtype)
        if self._u_rest is not None:  # the first instant after a reset
            y_now = y_meas.reshape(y_meas.shape[0], -1)[:, 0]
            self.observer.reset(y_now, self._u_rest.to(y_meas.dtype))
            self.action_map.reset(self._u_rest.to(y_meas.dtype))
            self._u_rest = None
        obs = self.observer.observe(y_meas, e, int_e, x).to(torch.float32)
        with torch.no_grad():
            p = self.module(obs)[..., 0].to(dtype)
        u = self.action_map.command(p, e, int_e)
        self.action_map.commit(u)
        self.observer.record(y_meas, u)
        return u


class EulerPolicyController(PolicyController):
    """A policy fed the forward-Euler error integral at its sample time (``error_integral = "euler"``).

    ``int_e[k] = int_e[k-1] + dt e[k-1]`` with ``int_e[0] = 0``: Simulink's Discrete-Time
    Integrator (Forward Euler, sample time Ts) as the author's observation subsystem has it. The
    sum lives at the sample instants, so the loop calls ``step`` alone at each of them
    (``sequential``); the held command between them still runs in chunks. The observation and
    the command are the declared kind's, as in ``PolicyController`` (the sum is their ``int e``).
    """

    prefilter = None
    sequential = True

    def initial_state(self, r0, y0, u0):
        super().initial_state(r0, y0, u0)
        self._int_e = torch.zeros(r0.shape[0], dtype=r0.dtype, device=r0.device)
        return torch.zeros(r0.shape[0], 0, dtype=r0.dtype, device=r0.device)

    def output(self, c, r_seen, y_meas, x=None):  # never called: the loop steps a sequential controller
        raise NotImplementedError("EulerPolicyController is sequential: the loop calls step()")

    def step(self, r_seen: torch.Tensor, y_meas: torch.Tensor, x: torch.Tensor | None = None) -> torch.Tensor:
        self._to(r_seen.device)
        e = r_seen - y_meas
        u = self._act(y_meas, e, self._int_e, x, r_seen.dtype)
        self._int_e = self._int_e + self.dt * e
        return u
