"""The closed valve loop: controller -> valve -> process -> measurement, batched in torch.

This is the one simulator of the project. The evaluation runs, the TorchRL env and the stability
analysis all advance the loop through ``LoopEngine.run``.

One simulator step ``n`` (``t = n h``) does, in order:

1. ``y_meas[n] = C z[n] + d_out[n]``, the flow the controller sees (``z`` is the process state;
   after ``reset_biased``, ``C z[n] + bias``: the author's Simulink reset, README "Two readings");
2. at the controller's sample instants, ``u[n] = controller(r_seen[n], y_meas[n])``, else the
   previous ``u`` is held;
3. ``x[n] = stiction(x[n-1], u[n] + d_in[n])`` (``plant.valve``, with the plant's ``clip`` and
   ``boundary`` readings);
4. ``z[n+1] = Phi z[n] + Gamma0 x[n-m] + Gamma1 x[n-m-1]``, the exact ZOH process update.

**Why chunks.** With a sticky valve, ``x`` is constant for long stretches, and while it is, the
process, the measurement, the controller's linear pre-filter and therefore every candidate command
are known in closed form for many steps ahead. The engine speculates that the valve stays stuck
over a chunk, computes the chunk with log-depth scans (``lti.lti_scan``), finds the first step at
which any valve of the batch would slip (the valve's own ``slips`` test), commits the chunk up to
and including that step, and carries on. The result equals the step-by-step recursion above to
rounding (tested to 1e-9), at a fraction of the per-step torch overhead: that is what lets
Expt-4's 2 million steps at h = 1 ms run in seconds.

**Whole sample periods.** A sampled controller (``dt > h``) commands its valve only at sample
instants, and in the hold that follows, with nothing added to the command, the valve cannot slip.
So when the loop stands at a sample instant with a whole period ahead and no plant-input
disturbance, nothing is speculative: the engine takes the period in one go (``_period_step``). It
computes the command and the one valve update, and then every flow of the period, the process
state at its end and the pre-filter state at its end as one product with matrices built once
from powers of ``Phi``. That is a few dozen torch calls per period instead of the two chunks of
the general path, and it is what the RL env runs on (tested equal to the general path to 1e-11).

Controllers whose memory is not a linear filter of the error (the Capaci compensator, a PID with
clamping anti-windup) set ``sequential = True``: ``step`` is called alone at each of their sample
instants, and the held command between instants is still advanced in chunks.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch

from valve_torchrl.plant.lti import (
    ContinuousLTI,
    DiscreteLTI,
    ScanPowers,
    _apply,
    discretize,
    lti_scan,
)
from valve_torchrl.plant.process import process_model
from valve_torchrl.plant.valve import BOUNDARIES, slips, stiction_step

__all__ = ["Controller", "LoopEngine", "LoopRecord", "Plant", "steps_per"]


def steps_per(period: float, h: float, key: str = "controller.dt") -> int:
    """Whole simulator steps in ``period``; a clear error when it is not a multiple of ``h``."""
    ratio = period / h
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ValueError(
            f"{key} = {period} s must be a positive whole multiple of sim.dt = {h} s "
            f"(got {ratio:.6g} steps)"
        )
    return n


@dataclass
class Plant:
    """Valve parameters and the discretised process, batched.

    Attributes
    ----------
    process : DiscreteLTI
        Exact ZOH process from valve position (%) to flow, ``Gamma`` shape ``(B, n)``.
    f_s, f_d : torch.Tensor
        Static and dynamic friction, %, shape ``(B,)``.
    clip : bool
        Whether the valve clips command and position to its travel [0, 100] % (``valve.clip``).
    boundary : str
        What the valve does at exactly ``|u - x| == fS``: ``"stick"`` or ``"zero"``
        (``valve.boundary``; ``plant.valve`` has both readings).
    """

    process: DiscreteLTI
    f_s: torch.Tensor
    f_d: torch.Tensor
    clip: bool = True
    boundary: str = "stick"

    @staticmethod
    def build(
        kind: str, k, T: float, L, f_s, f_d, h: float, batch: int,
        dtype: torch.dtype = torch.float64, device: torch.device | str | None = None,
        *, clip: bool = True, boundary: str = "stick",
    ) -> Plant:
        """Discretise a process kind; ``k``, ``L``, ``f_s`` and ``f_d`` are scalars or ``(batch,)``.

        ``clip`` and ``boundary`` are the valve model's readings (``plant.valve.stiction_step``).
        """
        if boundary not in BOUNDARIES:
            raise ValueError(f"valve.boundary must be one of {list(BOUNDARIES)}, got {boundary!r}")
        model, uses_k_and_L = process_model(kind, T)

        def per_env(v):
            return torch.as_tensor(v, dtype=torch.float64).expand(batch).clone()

        k = per_env(k if uses_k_and_L else 1.0)
        L = per_env(L if uses_k_and_L else 0.0)
        process = discretize(model, h, gain=k, L=L, dtype=dtype, device=device)
        return Plant(
            process=process,
            f_s=per_env(f_s).to(dtype=dtype, device=device),
            f_d=per_env(f_d).to(dtype=dtype, device=device),
            clip=bool(clip),
            boundary=boundary,
        )

    @property
    def batch(self) -> int:
        return self.f_s.shape[0]

    def dc_gain(self) -> torch.Tensor:
        """Static gain from valve position to flow, shape ``(B,)``."""
        return self.process.dc_gain()


class Controller(ABC):
    """What the loop needs of a controller.

    A controller has a linear pre-filter of the error ``e = r_seen - y_meas`` (its integrator and
    derivative filter, say), run every simulator step, and a memoryless output map evaluated at
    its sample instants, every ``dt`` seconds, and held in between. Sequential controllers
    (``sequential = True``) instead implement ``step`` and keep their own state.
    """

    dt: float  # sample time, s
    prefilter: ContinuousLTI | None = None  # driven by e; its states feed ``output``
    sequential: bool = False
    # ``output`` keeps memory from one sample instant to the next (an RL policy's previous command
    # or its history of flows and commands): the engine then calls it exactly once per committed
    # instant, never over a speculative chunk whose tail it would discard.
    stateful_output: bool = False
    # ``output`` also reads the valve position (a positioner's reading): ``output(c, r, y, x)``.
    measures_valve: bool = False

    @abstractmethod
    def initial_state(self, r0: torch.Tensor, y0: torch.Tensor, u0: torch.Tensor) -> torch.Tensor:
        """Pre-filter state at the start, shape ``(B, n_c)``: the loop starts at rest at ``u0``."""

    @abstractmethod
    def output(self, c: torch.Tensor, r_seen: torch.Tensor, y_meas: torch.Tensor) -> torch.Tensor:
        """Command ``u`` (%), from pre-filter states ``c`` ``(B, K, n_c)`` and ``(B, K)`` signals.

        A controller with ``measures_valve`` takes a fourth argument, the valve position ``x``
        (%, ``(B, K)``) at each step before that step's valve update.
        """

    def step(self, r_seen: torch.Tensor, y_meas: torch.Tensor) -> torch.Tensor:
        """One step of a sequential controller, ``(B,)`` -> ``(B,)`` (with ``measures_valve``, a third
        argument: the valve position ``x``, ``(B,)``)."""
        raise NotImplementedError


@dataclass
class LoopRecord:
    """Signals of ``K`` committed simulator steps, each shape ``(B, K)``.

    ``y`` is the measured flow (with output disturbances), ``y_true`` the process output, ``u`` the
    controller's command (%), ``x`` the valve position (%).
    """

    y: torch.Tensor
    y_true: torch.Tensor
    u: torch.Tensor
    x: torch.Tensor


class LoopEngine:
    """Runs a ``Plant`` under a ``Controller`` at simulator step ``h`` (see module docstring).

    Parameters
    ----------
    plant : Plant
        The batched plant.
    controller : Controller
        Its sample time must be a whole multiple of ``h``.
    h : float
        Simulator step, s.
    max_chunk : int
        Longest speculative chunk, steps; longer chunks amortise torch overhead better but waste
        more work when a valve slips early in them.
    whole_periods : bool
        Take whole sample periods of a sampled controller in one go where that is exact (module
        docstring). Off, every step goes through the general chunks; the two agree to rounding.
    """

    # Longest sample period taken whole, in steps: the period matrices grow as its square.
    MAX_PERIOD = 256
    # Longest delay line allocated whole, in steps; longer ones grow with the run (``_reach``).
    RING_EAGER = 4096

    def __init__(self, plant: Plant, controller: Controller, h: float, max_chunk: int = 2048,
                 whole_periods: bool = True):
        self.plant, self.controller, self.h = plant, controller, float(h)
        self.every = steps_per(controller.dt, h)
        # In the hold of a sampled command the valve cannot slip, unless it may jump to 0 at the
        # boundary (valve.boundary=zero): then every step of the hold is checked (general chunks).
        self._hold_sticks = plant.boundary == "stick"
        self._valve = {"clip": plant.clip, "boundary": plant.boundary}
        proc = plant.process
        self.dtype, self.device = proc.Phi.dtype, proc.Phi.device
        one_at_a_time = controller.sequential or controller.stateful_output
        self.max_chunk = 1 if one_at_a_time and self.every == 1 else int(max_chunk)
        self._chunk = min(64, self.max_chunk)
        self.proc_powers = ScanPowers(proc.Phi, self.max_chunk)
        self._m_full = proc.m.to(self.device).expand(plant.batch)  # whole-step delay, (B,)
        # The delay line holds x[n-1 .. n-m-1]; a delay far longer than anything the run reaches
        # would make it huge (plant.L = 1e8 at h = 0.1: 1e9 values per loop). Such a line starts
        # at RING_EAGER and grows with the steps run since a reset (``_reach``); see that method.
        self._lazy = int(self._m_full.max()) + 2 > self.RING_EAGER
        self._age = torch.zeros(plant.batch, dtype=torch.int64, device=self.device) if self._lazy else None
        self._set_delay(self.RING_EAGER - 2 if self._lazy else int(self._m_full.max()))
        self.Phi_T = proc.Phi.T.contiguous()
        self._C_col = proc.C[:, None]  # (n, 1): y = z @ C as a plain multiply for n = 1
        if controller.prefilter is not None and not controller.sequential:
            pre = discretize(controller.prefilter, h, dtype=self.dtype, device=self.device)
            self.pre_Gamma = pre.Gamma0 + pre.Gamma1  # no delay: Gamma1 is zero
            self.pre_powers = ScanPowers(pre.Phi, self.max_chunk)
        else:
            self.pre_Gamma = None
        use_periods = (whole_periods and not controller.sequential and self._hold_sticks
                       and 1 < self.every <= min(self.MAX_PERIOD, self.max_chunk))  # the maps need Phi^every
        self._period = None
        if use_periods:
            pre_maps = (self.pre_powers.powers, self.pre_Gamma) if self.pre_Gamma is not None else None
            self._period = _PeriodMaps(self.proc_powers.powers, proc.C, pre_maps, self.every)
        B = plant.batch
        self.n = 0  # global step: sample instants are where n % every == 0
        self.z = torch.zeros(B, proc.order, dtype=self.dtype, device=self.device)
        self.x = torch.zeros(B, dtype=self.dtype, device=self.device)
        self.hist = torch.zeros(B, self.hist_len, dtype=self.dtype, device=self.device)
        self.ptr = 0  # ring position of x[n]; x[n-i] is at (ptr - i) % hist_len
        self.c = torch.zeros(B, 0, dtype=self.dtype, device=self.device)
        self.u = torch.zeros(B, dtype=self.dtype, device=self.device)
        # Output bias added to the process output (``reset_biased``); None: no bias, no extra op.
        self.y_bias: torch.Tensor | None = None

    # ------------------------------------------------------------------ state
    def reset(self, y0: torch.Tensor, r0: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Put (the masked part of) the loop at rest at flow ``y0`` (shape ``(B,)``).

        The valve sits at ``x = y0 / gain`` with the delay line filled with ``x``, the process at
        its steady state, and the controller at rest at ``u = x`` (SPEC section 1).
        """
        y0 = torch.as_tensor(y0, dtype=self.dtype, device=self.device).expand(self.plant.batch)
        r0 = torch.as_tensor(r0, dtype=self.dtype, device=self.device).expand(self.plant.batch)
        x0 = y0 / self.plant.dc_gain()
        z0 = self.plant.process.steady_state(x0)
        c0 = self.controller.initial_state(r0, y0, x0).to(self.dtype)
        if self.y_bias is not None:  # a loop reset at rest carries no output bias
            self.y_bias = torch.zeros_like(self.y_bias) if mask is None else torch.where(mask, 0.0, self.y_bias)
        self._set_state(x0, z0, c0, mask)

    def reset_biased(self, bias: torch.Tensor, r0: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Start (the masked part of) the loop from a zero state under a constant output bias.

        The author's Simulink reset (``reading=author_code``, ``env.reset=output_bias``): the
        flow is ``y = bias + G(s) e^{-Ls} x`` with the process, the delay line, the valve and the
        command at 0 and the controller's pre-filter at its initial state, so at the start
        ``y = bias``. The bias (shape ``(B,)``, flow units) stays until the next reset; the valve
        position that holds a flow ``r`` is then ``(r - bias) / gain``, which may be negative.
        """
        B = self.plant.batch
        bias = torch.as_tensor(bias, dtype=self.dtype, device=self.device).expand(B)
        r0 = torch.as_tensor(r0, dtype=self.dtype, device=self.device).expand(B)
        zero = torch.zeros(B, dtype=self.dtype, device=self.device)
        z0 = torch.zeros(B, self.plant.process.order, dtype=self.dtype, device=self.device)
        c0 = self.controller.initial_state(r0, bias, zero).to(self.dtype)
        if mask is None or self.y_bias is None:
            self.y_bias = bias.clone() if mask is None else torch.where(mask, bias, zero)
        else:
            self.y_bias = torch.where(mask, bias, self.y_bias)
        self._set_state(zero, z0, c0, mask)

    def _set_state(self, x0: torch.Tensor, z0: torch.Tensor, c0: torch.Tensor, mask: torch.Tensor | None) -> None:
        """Valve ``x0`` (the delay line filled with it), process ``z0``, pre-filter ``c0``, command ``x0``."""
        if self._lazy:
            self._age = torch.zeros_like(self._age) if mask is None else torch.where(mask, 0, self._age)
        if mask is None:
            self.x, self.z, self.u = x0.clone(), z0, x0.clone()
            self.hist = x0[:, None].expand(-1, self.hist_len).clone()
            self.c = c0
        else:
            self.x = torch.where(mask, x0, self.x)
            self.u = torch.where(mask, x0, self.u)
            self.z = torch.where(mask[:, None], z0, self.z)
            self.hist = torch.where(mask[:, None], x0[:, None], self.hist)
            if self.c.shape != c0.shape:
                self.c = c0.clone()
            self.c = torch.where(mask[:, None], c0, self.c)

    def y_now(self) -> torch.Tensor:
        """Process output at the current step (before output disturbances), shape ``(B,)``."""
        y = self.z @ self.plant.process.C
        return y if self.y_bias is None else y + self.y_bias

    # -------------------------------------------------------------------- run
    def run(
        self,
        r_seen: torch.Tensor,
        d_in: torch.Tensor | None = None,
        d_out: torch.Tensor | None = None,
        record: bool = True,
    ) -> LoopRecord | None:
        """Advance ``K`` simulator steps.

        Parameters
        ----------
        r_seen : torch.Tensor
            Reference the controller sees at each step, shape ``(B, K)``.
        d_in, d_out : torch.Tensor, optional
            Plant-input and plant-output disturbances, shape ``(B, K)``.
        record : bool
            Whether to return the signals; the RL env only needs the state at the end.

        Returns
        -------
        LoopRecord or None
            The committed signals of the ``K`` steps (``None`` unless ``record``).
        """
        B, K = r_seen.shape
        if self._lazy:
            self._reach(K)
        rec = LoopRecord(*(torch.empty(B, K, dtype=self.dtype, device=self.device) for _ in range(4))) if record else None
        done = 0
        while done < K:
            if self._period is not None and d_in is None and self.n % self.every == 0 and K - done >= self.every:
                sl = slice(done, done + self.every)
                self._period_step(r_seen[:, sl], None if d_out is None else d_out[:, sl], rec, done)
                done += self.every
                continue
            n_chunk = min(self._plan(), K - done)
            sl = slice(done, done + n_chunk)
            accepted = self._chunk_step(
                r_seen[:, sl],
                None if d_in is None else d_in[:, sl],
                None if d_out is None else d_out[:, sl],
                rec, done,
            )
            done += accepted
            if self.every == 1:  # grow while the valve sticks; after a slip, restart near it
                full = accepted == n_chunk
                self._chunk = min(self.max_chunk, 2 * self._chunk) if full else max(1, accepted)
        return rec

    def _set_delay(self, cap: int) -> None:
        """Read the delay line with ``min(m, cap)`` steps of delay, in a line of ``cap + 2``."""
        self.m = torch.clamp(self._m_full, max=cap)
        self.m_col = self.m[:, None]
        self.m_uniform = int(self.m[0]) if bool((self.m == self.m[0]).all()) else None
        self.hist_len = int(self.m.max()) + 2
        self._rel_cache: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}

    def _reach(self, K: int) -> None:
        """Make a long delay line reach as far back as the next ``K`` steps can read, exactly.

        Before its reset a loop was at rest, with ``x`` at the value the line was filled with, so
        a read of ``x[n+j-m-1]`` earlier than the reset is that fill value. A loop ``a`` steps
        after its reset reads, over the next ``K`` steps, nothing older than ``a + K + 1`` steps
        unless that is before its reset. A line read with the capped delay ``M = min(m, cap)``,
        ``cap >= a + K``, therefore reads exactly what the full line would: the same history
        where ``m <= cap``, and the fill value where ``m > cap``, since then both reads land
        before the reset. The line keeps ``cap + 2`` values and doubles ``cap`` when the run
        outgrows it; its memory follows the steps run since a reset, not ``L / h``.
        """
        age = int(self._age.max())
        self._age += K
        need = min(int(self._m_full.max()), age + K)
        cap = self.hist_len - 2
        if need <= cap:
            return
        new_cap = min(int(self._m_full.max()), max(2 * cap, need))
        D, D_new = self.hist_len, new_cap + 2
        # The old line in age order, newest first (x[n-1] .. x[n-D]); re-laid with x[n] at 0.
        by_lag = self.hist[:, torch.remainder(self.ptr - torch.arange(1, D + 1, device=self.device), D)]
        hist = torch.empty(self.plant.batch, D_new, dtype=self.dtype, device=self.device)
        hist[:, D_new - D:] = by_lag.flip(1)
        # The oldest value is older than any reset (D - 2 >= the age): the loop's fill value.
        hist[:, : D_new - D] = by_lag[:, -1:]
        self.hist, self.ptr = hist, 0
        self._set_delay(new_cap)

    def _plan(self) -> int:
        """Length of the next speculative chunk.

        A sampled controller changes its command at sample instants, where the valve most likely
        slips: that step goes alone, and the rest of the hold, where the command is constant,
        goes as one chunk. A controller that acts every step grows its chunks while the valve
        sticks (``run``).
        """
        if self.every == 1:
            return self._chunk
        phase = self.n % self.every
        return 1 if phase == 0 else min(self.max_chunk, self.every - phase)

    def _delayed_inputs(self, K: int, x_next: torch.Tensor | None = None) -> torch.Tensor:
        """Valve positions ``x[n+j-m-1]`` for ``j = 0..K``, shape ``(B, K+1)``.

        Positions from step ``n`` on are ``x_next`` (shape ``(B,)``) when given, else the current
        position: a stuck valve, speculated.
        """
        x_next = self.x if x_next is None else x_next
        if self.m_uniform is not None:  # one delay for the batch: plain ring slices, no gather
            m, D = self.m_uniform, self.hist_len
            n_past = min(K + 1, m + 1)  # x[n+j-m-1] lies in the past for j <= m
            start = (self.ptr - m - 1) % D
            if start + n_past <= D:
                past = self.hist[:, start : start + n_past]
            else:
                past = torch.cat([self.hist[:, start:], self.hist[:, : n_past - (D - start)]], 1)
            if n_past == K + 1:
                return past
            return torch.cat([past, x_next[:, None].expand(-1, K + 1 - n_past)], 1)
        if K not in self._rel_cache:  # offsets from n, (B, K+1), and which reach into the past
            rel = torch.arange(K + 1, device=self.device) - 1 - self.m_col
            self._rel_cache[K] = (rel, rel < 0)
        rel, in_past = self._rel_cache[K]
        past = self.hist.gather(1, torch.remainder(rel + self.ptr, self.hist_len))
        return torch.where(in_past, past, x_next[:, None])

    def _chunk_step(self, r_seen, d_in, d_out, rec: LoopRecord | None, offset: int) -> int:
        """Speculate a stuck valve over the chunk, commit up to the first slip; returns steps done."""
        K = r_seen.shape[1]
        proc = self.plant.process
        seq = self._delayed_inputs(K)  # x[n+j-m-1], j = 0..K
        xb, xa = seq[:, :K], seq[:, 1:]
        v = xa[..., None] * proc.Gamma0[:, None, :] + xb[..., None] * proc.Gamma1[:, None, :]
        Z = lti_scan(self.proc_powers, self.z, v)  # z[n+1 .. n+K]
        Z_now = torch.cat([self.z[:, None], Z[:, :-1]], 1)  # z[n .. n+K-1]
        y_true = _apply(Z_now, self._C_col)[..., 0]
        if self.y_bias is not None:
            y_true = y_true + self.y_bias[:, None]
        y_meas = y_true if d_out is None else y_true + d_out
        ctrl = self.controller

        if ctrl.sequential:  # a sample instant alone (K == 1), or a stretch of its hold
            at_sample = self.n % self.every == 0
            if not at_sample:
                u = self.u[:, None].expand(-1, K)
            elif ctrl.measures_valve:  # the position before this step's valve update, as _output gives it
                u = ctrl.step(r_seen[:, 0], y_meas[:, 0], self.x)[:, None]
            else:
                u = ctrl.step(r_seen[:, 0], y_meas[:, 0])[:, None]
            C_next = self.c[:, None].expand(-1, K, -1)
        else:
            if self.pre_Gamma is not None:
                e = r_seen - y_meas
                C_next = lti_scan(self.pre_powers, self.c, e[..., None] * self.pre_Gamma)
                C_now = torch.cat([self.c[:, None], C_next[:, :-1]], 1)
            else:
                C_next = C_now = self.c[:, None].expand(-1, K, -1)
            u = self._outputs(C_now, r_seen, y_meas)
        # In the hold of a sampled command, with nothing added to it, the valve cannot slip: after
        # the sample instant's update, |u - x| is fD (it slipped) or at most fS (it stuck).
        holding = self.every > 1 and self.n % self.every != 0 and d_in is None and self._hold_sticks
        if holding:
            k, x_new = K - 1, self.x
            self.z = Z[:, K - 1]
        else:
            if torch.isnan(u).any():
                bad = self.n + int(torch.isnan(u).any(0).nonzero()[0])
                raise FloatingPointError(f"NaN in the loop: controller {type(ctrl).__name__} returned NaN at "
                                         f"step {bad} (t = {bad * self.h:.3f} s)")
            w = u if d_in is None else u + d_in
            slip = slips(self.x[:, None], w, self.plant.f_s[:, None], **self._valve).any(0)
            k = int(slip.to(torch.int8).argmax()) if bool(slip.any()) else K - 1
            x_new = stiction_step(self.x, w[:, k], self.plant.f_s, self.plant.f_d, **self._valve)
            # The process update of step k sees x[n+k-m]: the new position when m == 0.
            if self.m_uniform is not None:
                xa_k = x_new if self.m_uniform == 0 else xa[:, k]
            else:
                xa_k = torch.where(self.m == 0, x_new, xa[:, k])
            self.z = _apply(Z_now[:, k], self.Phi_T) + xa_k[:, None] * proc.Gamma0 + xb[:, k, None] * proc.Gamma1

        n_acc = k + 1
        if rec is not None:
            out = slice(offset, offset + n_acc)
            rec.y[:, out] = y_meas[:, :n_acc]
            rec.y_true[:, out] = y_true[:, :n_acc]
            rec.u[:, out] = u[:, :n_acc]
            rec.x[:, out] = self.x[:, None]
            rec.x[:, offset + k] = x_new
        self._push_history(n_acc, self.x, x_new)
        self.c = C_next[:, k]
        self.u = u[:, k]
        self.x = x_new
        self.n += n_acc
        return n_acc

    def _period_step(self, r_seen, d_out, rec: LoopRecord | None, offset: int) -> None:
        """One whole sample period from a sample instant, without plant-input disturbance.

        The command is set once and the valve updates once, at the instant; the rest of the
        period is the linear loop under a known input (module docstring). ``r_seen`` and
        ``d_out`` are ``(B, K)`` with ``K = every``.
        """
        K, maps, proc = self.every, self._period, self.plant.process
        y0 = _apply(self.z, self._C_col)[:, 0]  # flow at the instant, (B,)
        if self.y_bias is not None:
            y0 = y0 + self.y_bias
        y0_meas = y0 if d_out is None else y0 + d_out[:, 0]
        u = self._output(self.c[:, None], r_seen[:, :1], y0_meas[:, None])[:, 0]
        if torch.isnan(u).any():
            raise FloatingPointError(f"NaN in the loop: controller {type(self.controller).__name__} returned "
                                     f"NaN at step {self.n} (t = {self.n * self.h:.3f} s)")
        x_new = stiction_step(self.x, u, self.plant.f_s, self.plant.f_d, **self._valve)
        seq = self._delayed_inputs(K, x_new)  # x[n+j-m-1], j = 0..K, with x = x_new from n on
        if proc.order == 1:
            v = seq[:, 1:] * proc.Gamma0 + seq[:, :K] * proc.Gamma1  # (B, K)
        else:
            v = (seq[:, 1:, None] * proc.Gamma0[:, None, :] + seq[:, :K, None] * proc.Gamma1[:, None, :]).flatten(1)
        out = torch.cat([self.z, v], 1) @ maps.process  # (B, K-1+n): y[n+1 .. n+K-1], z[n+K]
        flows = out[:, : K - 1] if self.y_bias is None else out[:, : K - 1] + self.y_bias[:, None]
        y_true = torch.cat([y0[:, None], flows], 1)
        y_meas = y_true if d_out is None else y_true + d_out
        if maps.prefilter is not None:
            self.c = torch.cat([self.c, r_seen - y_meas], 1) @ maps.prefilter  # c[n+K]
        if rec is not None:
            rec.y[:, offset : offset + K] = y_meas
            rec.y_true[:, offset : offset + K] = y_true
            rec.u[:, offset : offset + K] = u[:, None]
            rec.x[:, offset : offset + K] = x_new[:, None]
        self._push_history(K, x_new, x_new)
        self.z = out[:, K - 1 :]
        self.u, self.x = u, x_new
        self.n += K

    def _outputs(self, C_now, r_seen, y_meas) -> torch.Tensor:
        """Commands over the chunk: the output map at sample instants, held in between.

        ``_plan`` never lets a chunk of a sampled controller cross a sample instant: it is either
        the instant alone or a stretch of the hold.
        """
        if self.every == 1 or self.n % self.every == 0:
            return self._output(C_now, r_seen, y_meas)
        return self.u[:, None].expand_as(r_seen)

    def _output(self, C_now, r_seen, y_meas) -> torch.Tensor:
        """The controller's output map; a valve-measuring controller also gets the position.

        Over a speculative chunk the valve is stuck at ``self.x`` up to the first slip, and the
        steps after it are discarded, so ``self.x`` is the position each committed step sees.
        """
        if self.controller.measures_valve:
            return self.controller.output(C_now, r_seen, y_meas, self.x[:, None].expand_as(r_seen))
        return self.controller.output(C_now, r_seen, y_meas)

    def _push_history(self, n_acc: int, x_stuck: torch.Tensor, x_new: torch.Tensor) -> None:
        """Record ``x`` for the committed steps: ``x_stuck`` for all but the last, then ``x_new``."""
        D = self.hist_len
        stuck = min(n_acc - 1, D)
        start = (self.ptr + n_acc - 1 - stuck) % D  # only the last D positions survive
        # Plain slices (at most two, around the ring's end): advanced-index writes are far slower.
        first = min(stuck, D - start)
        if first:
            self.hist[:, start : start + first] = x_stuck[:, None]
        if stuck > first:
            self.hist[:, : stuck - first] = x_stuck[:, None]
        self.hist[:, (self.ptr + n_acc - 1) % D] = x_new
        self.ptr = (self.ptr + n_acc) % D


class _PeriodMaps:
    """Matrices that advance the linear part of the loop over one sample period of ``K`` steps.

    With the valve input known over the period, ``v_i = Gamma0 x[n+i-m] + Gamma1 x[n+i-m-1]``
    (``i = 0..K-1``, shape ``(B, K n)`` flattened), and ``z[n+j] = Phi^j z[n] + sum_{i<j}
    Phi^{j-1-i} v_i``:

    - ``process`` ``(n + K n, K - 1 + n)`` maps ``[z[n], v]`` to ``[y[n+1 .. n+K-1], z[n+K]]``;
    - ``prefilter`` ``(n_c + K, n_c)`` maps ``[c[n], e[n .. n+K-1]]`` to ``c[n+K]`` for a pre-filter
      ``c[j+1] = Phi_c c[j] + Gamma_c e[j]``.

    Both are built once, from the powers ``Phi^0 .. Phi^K`` that ``ScanPowers`` already holds.
    """

    def __init__(self, P: torch.Tensor, C: torch.Tensor, pre: tuple[torch.Tensor, torch.Tensor] | None, K: int):
        self.process = self._process_map(P, C, K)
        self.prefilter = None if pre is None else self._prefilter_map(*pre, K)

    @staticmethod
    def _process_map(P: torch.Tensor, C: torch.Tensor, K: int) -> torch.Tensor:
        n = P.shape[-1]
        M = torch.zeros(n + K * n, K - 1 + n, dtype=P.dtype, device=P.device)
        for j in range(1, K):  # y[n+j] = C Phi^j z[n] + sum_{i<j} C Phi^{j-1-i} v_i
            M[:n, j - 1] = C @ P[j]
            for i in range(j):
                M[n + i * n : n + (i + 1) * n, j - 1] = C @ P[j - 1 - i]
        M[:n, K - 1 :] = P[K].T  # z[n+K] = Phi^K z[n] + sum_i Phi^{K-1-i} v_i
        for i in range(K):
            M[n + i * n : n + (i + 1) * n, K - 1 :] = P[K - 1 - i].T
        return M

    @staticmethod
    def _prefilter_map(P: torch.Tensor, Gamma: torch.Tensor, K: int) -> torch.Tensor:
        # c[n+K] = Phi^K c[n] + sum_j Phi^{K-1-j} Gamma e[j]
        return torch.cat([P[K].T] + [(P[K - 1 - j] @ Gamma)[None, :] for j in range(K)], 0)
