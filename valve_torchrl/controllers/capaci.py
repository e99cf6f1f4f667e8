"""di Capaci & Scali's two-move stiction compensator: the paper's PID plus a two-move sequence.

The paper (eq. ``Capaci_equations``) gives the sequence applied at the compensation instant ``k``:

    u_k     = u_{k-1} + a fS_hat         if u_{k-1} >= x_ss_hat,  else u_{k-1} - a fS_hat
    u_{k+1} = x_ss_hat - fD_hat          if u_{k-1} >= x_ss_hat,  else x_ss_hat + fD_hat
    u_{k+j} = u_{k+1} = u_ss             for j > 1

Why it works on the stiction model (``plant.valve``), taking the first branch: the first move, of
amplitude ``a fS_hat`` with ``a > 1``, makes the stuck valve slip upward, so afterwards its
position is known exactly, ``x_k = u_k - fD``, whatever it was before. The second move goes down by
``u_k - x_ss_hat = (u_{k-1} - x_ss_hat) + a fS_hat > fS`` from that known position, so the valve
surely slips again and stops at ``x_{k+1} = u_{k+1} + fD = x_ss_hat`` when ``fD_hat = fD``. Holding
``u_ss`` keeps it there, because ``|u_ss - x_ss_hat| = fD < fS``. With ``fD_hat != fD`` the valve
ends at ``x_ss_hat + (fD - fD_hat)`` (first branch) or ``x_ss_hat - (fD - fD_hat)`` (second).

The first slip is certain when ``u_{k-1} - x_{k-1} > (1 - a) fS`` (first branch; mirrored in the
second), which holds for any stuck valve when ``a >= 2`` and, for ``1 < a < 2``, in the usual case
where the PID has wound its command toward the side the valve has to go (``x_{k-1} <= x_ss_hat <=
u_{k-1}``). If the first move does not slip, the valve is still stuck at ``x_{k-1} >= u_{k-1} +
(a - 1) fS >= x_ss_hat + (a - 1) fS``, so the second move, ``x_ss_hat - fD_hat``, is more than
``fD + (a - 1) fS`` below it: it slips, downward, onto ``x_ss_hat`` as soon as ``(a - 1) fS > fS -
fD``. Hence, with exact estimates and away from the travel ends, **the valve ends exactly at
x_ss_hat from any stuck start when a > 2 - fD/fS** (1.58 for the nominal valve; this project's
default is ``a = 2``). Below that bound there is a narrow band of starts, the valve stuck between
``u_{k-1} + (a - 1) fS`` and ``x_ss_hat + fS - fD`` above the target (mirrored below), where neither
move slips and the hold keeps the old offset until the next release. Near the travel ends the first
move can be clipped to 0 or 100 %, which shortens the second move and can leave it inside the
deadband. With wrong estimates nothing is guaranteed; the paper notes the scheme "is highly
dependent on the accurate estimations of friction parameters".

The paper gives the equation but not the logic around it, so the following are **(reading)**s of
the paper and of di Capaci & Scali, documented here (and to be carried to the README):

- **x_ss_hat** is the valve position that gives the current reference at steady state,
  ``r_seen / k_hat`` at the compensation instant, with ``k_hat`` the process-gain estimate
  (``controller.k_hat``; on the ``Gp`` plant of Expt-6 the gain is 1 and the user sets it).
- **At rest**: the measured flow moved less than ``rest_tol`` (max - min) over the last
  ``rest_window_s`` seconds, a rolling window of ``W = rest_window_s / dt`` controller steps
  (``W + 1`` samples), and ``|e| > e_tol`` (below it there is nothing to compensate). The window
  counts only samples taken since the last event (the start of the run, a setpoint change, a
  compensation or a return to PID), so the PID has run at least one window on its own before any
  compensation.
- **Setpoint change**: ``|r_seen - r_anchor| > release_tol``, where ``r_anchor`` is the reference
  seen at the last event. In PID mode it restarts the rest window; in hold mode it releases.
- **The two moves** take two consecutive controller steps; the controller runs every simulator step
  as the PID does. Once started, the pair always completes: stopping after the first move would
  leave the valve at its overshoot position.
- **Hold and release**: after the moves ``u_ss`` is held until the reference changes (above) or
  ``|e| > |e_c| + release_tol``, with ``e_c`` the error at the compensation instant. After the
  moves the flow moves monotonically (first-order lag) from ``y_c`` to ``k x_final``, so ``|e|``
  stays within ``max(|e_c|, |e_final|)``; only a disturbance, or a residual offset more than
  ``release_tol`` above ``|e_c|`` (a badly wrong estimate), crosses the threshold. A smaller
  residual offset is held, not re-compensated: with a wrong ``fD_hat`` a retry from ``u_ss`` takes
  the other branch and misses by the same ``|fD - fD_hat|`` on the other side, wearing the valve
  for nothing. (Only the unmoved-band case above would gain from a retry; none is made.)
- **Bumpless return**: at the release step the PID's integral state is set so that the PID law
  gives the held ``u_ss`` at that step (``Ki c1 = u_ss - Kp e - Kd N (e - c2)``); from then on the
  PID runs from there, without a kick. The derivative filter keeps filtering ``e`` throughout.
  With ``Ki = 0`` there is no integral to set and the return is not bumpless.

The controller is batched: each batch element has its own mode (PID, second move due, hold), and
every decision is a ``torch.where``; only time is a Python loop (the loop engine calls ``step``
once per simulator step, ``sequential = True``). Each step costs one ``aminmax`` over the window,
``(B, W + 1)``.
"""

from __future__ import annotations

import math

import torch

from valve_torchrl.config import CapaciConfig, ConfigError
from valve_torchrl.controllers.pid import PID
from valve_torchrl.plant.loop import steps_per

__all__ = ["Capaci", "two_move"]

# Modes, per batch element.
MODE_PID = 0  # the PID drives the valve; the rest detector watches the flow
MODE_MOVE2 = 1  # the first move went out last step; the second is due now
MODE_HOLD = 2  # u_ss is held until a release


def two_move(
    u_prev: torch.Tensor, x_ss: torch.Tensor, fS_hat: float, fD_hat: float, a: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """The paper's two moves, from the last command and the target valve position.

    Parameters
    ----------
    u_prev : torch.Tensor
        The command before the compensation instant, ``u_{k-1}``, %, shape ``(B,)``.
    x_ss : torch.Tensor
        Estimated steady-state valve position ``x_ss_hat``, %, shape ``(B,)``.
    fS_hat, fD_hat : float
        Static and dynamic friction estimates, %.
    a : float
        Amplitude factor of the first move, ``> 1``.

    Returns
    -------
    u_k, u_ss : torch.Tensor
        The first move and the second (held) command, %, each shape ``(B,)``.
    """
    up = u_prev >= x_ss
    u_k = torch.where(up, u_prev + a * fS_hat, u_prev - a * fS_hat)
    u_ss = torch.where(up, x_ss - fD_hat, x_ss + fD_hat)
    return u_k, u_ss


class Capaci(PID):
    """The paper's PID plus di Capaci & Scali's two-move compensation at rest.

    Parameters
    ----------
    Kp, Ki, Kd, N, dt, saturate, anti_windup, u_min, u_max
        The PID's (see ``PID``); ``dt`` is the simulator step, s.
    fS_hat, fD_hat : float
        Friction estimates, %, ``0 <= fD_hat <= fS_hat``.
    k_hat : float
        Process-gain estimate, flow per % open, ``> 0``: ``x_ss_hat = r_seen / k_hat``.
    a : float
        First-move amplitude factor, ``> 1``.
    rest_window_s : float
        Rest-detection window, s, a whole multiple of ``dt``.
    rest_tol : float
        At rest when the flow's range over the window is below this, flow units.
    e_tol : float
        Compensate only when ``|e|`` exceeds this at rest, flow units.
    release_tol : float
        Reference change (flow units) that restarts the window or ends a hold, and the error
        margin above ``|e_c|`` that ends a hold.
    """

    sequential = True

    def __init__(
        self, Kp, Ki, Kd, N, dt, *, fS_hat, fD_hat, k_hat, a, rest_window_s, rest_tol, e_tol,
        release_tol, saturate=False, anti_windup=True, u_min=0.0, u_max=100.0,
    ):
        super().__init__(Kp, Ki, Kd, N, dt, saturate, anti_windup, u_min, u_max)
        # The PID decides whether its own memory is nonlinear (clamping); this class is stepped
        # one step at a time either way.
        self._pid_clamps = self.sequential
        self.sequential = True
        self.fS_hat, self.fD_hat, self.k_hat, self.a = float(fS_hat), float(fD_hat), float(k_hat), float(a)
        self.window = steps_per(rest_window_s, self.dt, "controller.rest_window_s")
        self.rest_tol, self.e_tol, self.release_tol = float(rest_tol), float(e_tol), float(release_tol)

    @classmethod
    def from_config(cls, cfg: CapaciConfig) -> Capaci:
        """Build from ``controller=capaci``; a ``ConfigError`` (a ``ValueError``) names a bad key."""

        def need(ok: bool, key: str, rule: str, value) -> None:
            if not ok:
                raise ConfigError(f"controller.{key} must be {rule}, got {value!r}")

        finite = math.isfinite
        need(finite(cfg.dt) and cfg.dt > 0, "dt", "> 0 s", cfg.dt)
        need(finite(cfg.a) and cfg.a > 1, "a", "> 1 (the first move must exceed fS_hat)", cfg.a)
        need(finite(cfg.fS_hat) and cfg.fS_hat >= 0, "fS_hat", ">= 0 %", cfg.fS_hat)
        need(finite(cfg.fD_hat) and cfg.fD_hat >= 0, "fD_hat", ">= 0 %", cfg.fD_hat)
        need(cfg.fD_hat <= cfg.fS_hat, "fD_hat", f"<= controller.fS_hat = {cfg.fS_hat}", cfg.fD_hat)
        need(finite(cfg.k_hat) and cfg.k_hat > 0, "k_hat", "> 0 (flow per % open)", cfg.k_hat)
        need(finite(cfg.rest_window_s) and cfg.rest_window_s > 0, "rest_window_s", "> 0 s",
             cfg.rest_window_s)
        for key in ("rest_tol", "e_tol", "release_tol"):
            value = getattr(cfg, key)
            need(finite(value) and value >= 0, key, ">= 0 (flow units)", value)
        try:
            return cls(
                cfg.Kp, cfg.Ki, cfg.Kd, cfg.N, cfg.dt, fS_hat=cfg.fS_hat, fD_hat=cfg.fD_hat,
                k_hat=cfg.k_hat, a=cfg.a, rest_window_s=cfg.rest_window_s, rest_tol=cfg.rest_tol,
                e_tol=cfg.e_tol, release_tol=cfg.release_tol, saturate=cfg.saturate,
                anti_windup=cfg.anti_windup, u_min=cfg.u_min, u_max=cfg.u_max,
            )
        except ValueError as err:  # rest_window_s not a whole multiple of dt
            raise ConfigError(str(err)) from None

    # ------------------------------------------------------------------ state
    def initial_state(self, r0, y0, u0):
        """Reset every batch element to PID mode at rest at ``u0``; returns a ``(B, 0)`` tensor.

        The start counts as an event: the rest window starts empty and ``r_anchor = r0``.
        """
        empty = super().initial_state(r0, y0, u0)  # sequential: sets the PID state and matrices
        B, like = r0.shape[0], dict(dtype=r0.dtype, device=r0.device)
        self._mode = torch.full((B,), MODE_PID, dtype=torch.long, device=r0.device)
        self._ybuf = y0.to(**like)[:, None].expand(B, self.window + 1).clone()
        self._ptr = 0
        self._count = torch.zeros(B, dtype=torch.long, device=r0.device)  # samples since event
        self._r_anchor = r0.to(**like).clone()
        self._u_prev = u0.to(**like).clone()
        self._u_ss = u0.to(**like).clone()
        self._x_ss = u0.to(**like).clone()
        self._e_c = torch.zeros(B, **like)
        return empty

    def output(self, c, r_seen, y_meas):
        raise NotImplementedError("Capaci is sequential: the loop calls step(), not output()")

    @property
    def mode(self) -> torch.Tensor:
        """Current mode per batch element (0 PID, 1 second move due, 2 hold), shape ``(B,)``."""
        return self._mode

    @property
    def x_ss_hat(self) -> torch.Tensor:
        """Target valve position of the latest compensation, %, shape ``(B,)``."""
        return self._x_ss

    # ------------------------------------------------------------------- step
    def _pid_step(self, r_seen: torch.Tensor, y_meas: torch.Tensor) -> torch.Tensor:
        """The PID's command this step, and its state advanced by one step (``PID`` semantics)."""
        if self._pid_clamps:
            return PID.step(self, r_seen, y_meas)
        # Without clamping the PID is linear: the non-sequential PID's exact update, one step.
        e = r_seen - y_meas
        c = self._state
        u = self._law(c[:, 0], c[:, 1], e)
        self._state = c @ self._Phi_T + e[:, None] * self._Gamma
        return u

    def step(self, r_seen, y_meas):
        """One controller step: ``(B,)`` reference seen and measured flow -> command ``u``, %."""
        e = r_seen - y_meas
        # Rest detector: the flow's range over the last W + 1 samples, valid once they all date
        # from after the last event.
        self._ybuf[:, self._ptr] = y_meas
        self._ptr = (self._ptr + 1) % (self.window + 1)
        self._count = self._count + 1
        lo, hi = torch.aminmax(self._ybuf, dim=1)
        at_rest = (self._count > self.window) & (hi - lo < self.rest_tol)
        ref_moved = (r_seen - self._r_anchor).abs() > self.release_tol

        in_pid = self._mode == MODE_PID
        in_move2 = self._mode == MODE_MOVE2
        in_hold = self._mode == MODE_HOLD
        release = in_hold & (ref_moved | (e.abs() > self._e_c.abs() + self.release_tol))

        if self.Ki != 0:  # bumpless: the PID law gives the held command at the release step
            c1_held = (self._u_prev - self.Kp * e - self.Kd * self.N * (e - self._state[:, 1])) / self.Ki
            self._state[:, 0] = torch.where(release, c1_held, self._state[:, 0])
        u_pid = self._pid_step(r_seen, y_meas)

        trigger = in_pid & ~ref_moved & at_rest & (e.abs() > self.e_tol)
        x_ss = r_seen / self.k_hat
        u_first, u_ss = two_move(self._u_prev, x_ss, self.fS_hat, self.fD_hat, self.a)
        self._x_ss = torch.where(trigger, x_ss, self._x_ss)
        self._u_ss = torch.where(trigger, u_ss, self._u_ss)
        self._e_c = torch.where(trigger, e, self._e_c)

        holding = in_move2 | (in_hold & ~release)
        u = torch.where(trigger, u_first, torch.where(holding, self._u_ss, u_pid))

        event = trigger | release | (in_pid & ref_moved)
        self._count = torch.where(event, torch.ones_like(self._count), self._count)
        self._r_anchor = torch.where(event, r_seen, self._r_anchor)
        mode = torch.where(trigger, MODE_MOVE2, self._mode)
        mode = torch.where(in_move2, MODE_HOLD, mode)
        self._mode = torch.where(release, MODE_PID, mode)
        self._u_prev = u
        return u
