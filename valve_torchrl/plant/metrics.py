"""Run metrics of SPEC section 3, accumulated over segments of a run, batched.

With ``e = r - y`` against the clean reference ``r`` and the measured flow ``y``, at every
simulator step (``t = n h``):

- errors: ``iae = sum |e| h``, ``ise = sum e^2 h``, ``itae = sum t |e| h`` (rectangle rule at ``h``);
- ``ss_error``: mean ``|e|`` over the last 10 % of the steps;
- step response (single-step runs only, else NaN), for a step from ``y0`` to ``r``:
  ``overshoot_pct = 100 max(0, max_n (y - r) / (r - y0))`` (0 without overshoot, as MATLAB's
  ``stepinfo``); ``settling_time_s`` is the last time ``|y - r| > 2 % |r - y0|`` (the run's
  length, with ``settled = False``, if it is still outside the band at the end);
  ``rise_time_s`` runs from the first time the response covers 10 % of the step to the first time
  it covers 90 % (NaN if it never does);
- valve wear, counted from the loop's rest state before the run: ``valve_travel = sum |dx|``,
  ``valve_reversals`` = sign changes of ``dx`` (zeros skipped), ``control_tv = sum |du|``.

One code path serves whole traces and long runs: ``compute_metrics`` feeds a whole trace to a
``MetricsAccumulator`` as one segment. The valve-wear counts are a ``WearCounter`` of their own,
which the training env also runs, one agent step at a time, for the reward's wear costs
(``reward.travel_weight`` and kin): an episode's per-step costs sum to what ``compute_metrics``
gives for its trace.
"""

from __future__ import annotations

import math

import torch

__all__ = ["METRIC_KEYS", "MetricsAccumulator", "WearCounter", "compute_metrics"]

METRIC_KEYS = (
    "iae", "ise", "itae", "overshoot_pct", "settling_time_s", "rise_time_s", "ss_error",
    "valve_travel", "valve_reversals", "control_tv",
)

_BAND = 0.02  # settling band, fraction of the step
_RISE = (0.1, 0.9)


class WearCounter:
    """Valve travel, valve reversals and command variation of consecutive segments, batched.

    SPEC section 3's wear metrics, counted from the loop's rest state ``(x0, u0)`` before the
    first segment: ``travel = sum |dx|``, ``reversals`` = sign changes of ``dx`` with zeros skipped
    (the last nonzero sign is carried from one segment to the next), ``tv = sum |du|``. Each
    :meth:`update` returns the segment's own counts, so a run cut into segments of any length
    (the evaluation's long segments, or the env's agent steps) sums to the counts of the whole.

    Parameters
    ----------
    x0, u0 : torch.Tensor
        Valve position and command at rest before the run, %, shape ``(B,)``.
    """

    def __init__(self, x0: torch.Tensor, u0: torch.Tensor):
        self.xu_prev = torch.stack([x0, u0], 1).to(torch.float64)  # (B, 2): the last (x, u)
        self.last_sign = torch.zeros_like(self.xu_prev[:, 0])  # sign of the last nonzero dx (0: none yet)

    @property
    def x_prev(self) -> torch.Tensor:
        """The last valve position counted, %, ``(B,)``."""
        return self.xu_prev[:, 0]

    @property
    def u_prev(self) -> torch.Tensor:
        """The last command counted, %, ``(B,)``."""
        return self.xu_prev[:, 1]

    def reset(self, x0: torch.Tensor, u0: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Start (the ``mask``ed runs) afresh from rest at ``(x0, u0)``, each ``(B,)``."""
        if mask is None:
            self.__init__(x0, u0)
            return
        self.xu_prev = torch.where(mask[:, None], torch.stack([x0, u0], 1).to(torch.float64), self.xu_prev)
        self.last_sign = torch.where(mask, 0.0, self.last_sign)

    def update(self, u: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The next ``K`` steps' command and valve position, ``(B, K)``, %.

        Returns
        -------
        travel, reversals, tv : torch.Tensor
            This segment's ``sum |dx|`` (%), reversals (a count, float64) and ``sum |du|`` (%),
            each ``(B,)``.
        """
        if u.shape[1] == 1:  # one step: the same counts by fewer operations
            return self.step(u[:, 0], x[:, 0])
        u, x = u.to(torch.float64), x.to(torch.float64)
        dx = torch.diff(x, dim=1, prepend=self.x_prev[:, None])
        travel = dx.abs().sum(1)
        tv = torch.diff(u, dim=1, prepend=self.u_prev[:, None]).abs().sum(1)
        reversals = self._reversals(torch.sign(dx))
        self.xu_prev = torch.stack([x[:, -1], u[:, -1]], 1)
        return travel, reversals, tv

    def step(self, u: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One step's counts for the step's command and valve position ``u``, ``x``, each ``(B,)``:
        ``|dx|`` (%), the reversal (0 or 1) and ``|du|`` (%), each ``(B,)`` float64, as :meth:`update`.

        The training env's per-agent-step wear (``envs.ValveEnv``), in as few tensor operations as
        the counts allow (its ``env.step`` budget, issue 15): a reversal is a nonzero ``dx`` of the
        sign opposite to the last nonzero one (``sign * last_sign < 0``), as :meth:`update` counts.
        The signs are -1, 0 or 1, so the last nonzero one is ``sign(2 sign + last_sign)``: ``sign``
        where it is nonzero, else ``last_sign`` (one fused add and a sign, not a compare and a where).
        """
        xu = torch.stack([x, u], 1).to(torch.float64)  # a new tensor: the state aliases no caller's
        d = xu - self.xu_prev
        self.xu_prev = xu
        sign = torch.sign(d[:, 0])
        reversal = (sign * self.last_sign < 0).to(torch.float64)
        self.last_sign = torch.sign(torch.add(self.last_sign, sign, alpha=2.0))
        size = d.abs()
        return size[:, 0], reversal, size[:, 1]

    def _reversals(self, sign: torch.Tensor) -> torch.Tensor:
        """Sign changes between consecutive nonzero entries, carrying the last sign across segments."""
        K = sign.shape[1]
        idx = torch.arange(K, device=sign.device).expand_as(sign)
        last_idx = torch.where(sign != 0, idx, torch.full_like(idx, -1)).cummax(1).values
        filled = torch.where(last_idx >= 0, sign.gather(1, last_idx.clamp(min=0)), self.last_sign[:, None])
        before = torch.cat([self.last_sign[:, None], filled[:, :-1]], 1)
        rev = ((sign != 0) & (before != 0) & (sign != before)).sum(1)
        self.last_sign = filled[:, -1].clone()
        return rev.to(torch.float64)


class MetricsAccumulator:
    """Accumulates the metrics of ``B`` runs of ``n_steps`` simulator steps, segment by segment.

    Parameters
    ----------
    h : float
        Simulator step, s.
    n_steps : int
        Total steps of the run (fixes the ``ss_error`` window).
    x0, u0 : torch.Tensor
        Valve position and command at rest before the run, %, shape ``(B,)``.
    step_from : torch.Tensor, optional
        ``y0`` of a single-step run, shape ``(B,)``; ``None`` skips the step-response metrics.
    step_to : torch.Tensor, optional
        The step's final reference ``r``, shape ``(B,)``.
    """

    def __init__(self, h, n_steps, x0, u0, step_from=None, step_to=None):
        self.h, self.n_steps = float(h), int(n_steps)
        self.ss_start = self.n_steps - max(1, math.ceil(0.1 * self.n_steps))
        zeros = torch.zeros_like(x0, dtype=torch.float64)
        self.sums = {k: zeros.clone() for k in ("iae", "ise", "itae", "ss", "travel", "tv", "rev")}
        self.wear = WearCounter(x0, u0)
        self.step = step_from is not None
        if self.step:
            self.y0, self.r_end = step_from.to(torch.float64), step_to.to(torch.float64)
            self.span = self.r_end - self.y0
            self.peak = torch.full_like(zeros, -math.inf)  # max of (y - r) / (r - y0)
            self.last_out = torch.full_like(zeros, -1, dtype=torch.int64)
            self.cross = {q: torch.full_like(zeros, -1, dtype=torch.int64) for q in _RISE}
        self.n_seen = 0

    def update(self, r: torch.Tensor, y: torch.Tensor, u: torch.Tensor, x: torch.Tensor) -> None:
        """Add the next ``K`` steps: clean reference, measured flow, command, valve; ``(B, K)``."""
        r, y, u, x = (v.to(torch.float64) for v in (r, y, u, x))
        K, n0, h = r.shape[1], self.n_seen, self.h
        n = torch.arange(n0, n0 + K, dtype=torch.float64, device=r.device)
        ae = (r - y).abs()
        s = self.sums
        s["iae"] += ae.sum(1) * h
        s["ise"] += ((r - y) ** 2).sum(1) * h
        s["itae"] += (ae * n * h).sum(1) * h
        s["ss"] += ae[:, n >= self.ss_start].sum(1)
        travel, reversals, tv = self.wear.update(u, x)
        s["travel"] += travel
        s["tv"] += tv
        s["rev"] += reversals
        if self.step:
            self._update_step(y, n0)
        self.n_seen += K

    def _update_step(self, y: torch.Tensor, n0: int) -> None:
        span = self.span[:, None]
        progress = (y - self.y0[:, None]) / span  # fraction of the step covered
        self.peak = torch.maximum(self.peak, (progress - 1.0).max(1).values)
        K = y.shape[1]
        idx = torch.arange(n0, n0 + K, device=y.device).expand_as(y)
        outside = (y - self.r_end[:, None]).abs() > _BAND * span.abs()
        last = torch.where(outside, idx, torch.full_like(idx, -1)).max(1).values
        self.last_out = torch.maximum(self.last_out, last)
        for q, first in self.cross.items():
            hit = progress >= q
            cand = torch.where(hit, idx, torch.full_like(idx, n0 + K)).min(1).values
            self.cross[q] = torch.where((first < 0) & hit.any(1), cand, first)

    def result(self) -> dict[str, torch.Tensor]:
        """Metrics, each shape ``(B,)`` (float64), plus ``settled`` (bool) for step runs."""
        s, h = self.sums, self.h
        n_ss = self.n_seen - self.ss_start
        out = {
            "iae": s["iae"], "ise": s["ise"], "itae": s["itae"],
            "ss_error": s["ss"] / max(n_ss, 1),
            "valve_travel": s["travel"], "valve_reversals": s["rev"], "control_tv": s["tv"],
        }
        nan = torch.full_like(s["iae"], math.nan)
        if not self.step:
            out.update(overshoot_pct=nan, settling_time_s=nan, rise_time_s=nan)
            return out
        settled = self.last_out < self.n_seen - 1
        out["overshoot_pct"] = 100.0 * self.peak.clamp(min=0.0)
        out["settling_time_s"] = torch.where(
            settled, self.last_out.clamp(min=0).to(torch.float64) * h, torch.full_like(nan, self.n_seen * h)
        )
        lo, hi = self.cross[_RISE[0]], self.cross[_RISE[1]]
        out["rise_time_s"] = torch.where((lo >= 0) & (hi >= 0), (hi - lo).to(torch.float64) * h, nan)
        out["settled"] = settled
        return out


def compute_metrics(h, r, y, u, x, x0, u0, step_from=None, step_to=None) -> dict[str, torch.Tensor]:
    """Metrics of whole traces ``(B, N)``; see ``MetricsAccumulator`` for the arguments."""
    acc = MetricsAccumulator(h, r.shape[1], x0, u0, step_from, step_to)
    acc.update(r, y, u, x)
    return acc.result()
