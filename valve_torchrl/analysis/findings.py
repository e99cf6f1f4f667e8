"""The paper's qualitative findings (SPEC section 3) as explicit rules over our numbers.

The paper states its results in words ("the PID overshoots and settles in about 700 s", "RL
clamps at about 35"). Each function here turns one such sentence into checks on the metrics of
``metrics.json`` (and, where the words are about the shape of a curve, on a summary of
``trace.csv`` from :func:`trace_summary`), and returns a :class:`Finding`:

- ``reproduced``: every check holds;
- ``not reproduced``: no check holds;
- ``mixed``: some hold and some do not;
- ``not run``: an input the rule needs is missing (experiment or controller not run).

Every threshold is a module constant below, with the reason for its value. They are fixed from
the paper's words and from control conventions, not tuned to our results; the paper's own numbers
(700 s, 220 s, 35) come from :mod:`valve_torchrl.paper`. The RL controller is ``ddpg`` and the
baseline is ``pid``; the Capaci compensator takes no part in the paper's claims. The rules are
pure functions of loaded results; :data:`FINDINGS` lists them in the paper's order with the
inputs each reads, and the report renders what :func:`evaluate_findings` returns.

Readings (ours, **reading**):

- A controller is *affected* by a disturbance when its IAE exceeds its Expt-2 IAE (the same
  waveform, the benchmark noise only) by more than :data:`AFFECTED_IAE_RATIO`.
- "Affected alike" means the two controllers' IAE ratios to Expt-2 lie within a factor
  :data:`ALIKE_FACTOR` of each other.
- "Ripples" are valve reversals and command activity (``control_tv``) beyond the PID's.
- "PID lags" is the delay that best aligns the flow with the reference (:func:`tracking_lag`).
- "Clamps at about 35" is a top level of the flow (its :data:`TOP_QUANTILE` quantile, not its
  maximum: the loop starts at rest at the reference's first value, 50, and may fall from there)
  near 35 that is also a flat top: where the reference rises above the clamp, the flow stays near
  that level for most of the run.
- The Expt-1 DoE finding (RL is smooth with both factors low, and its oscillation comes mainly
  from the delay) is the paper's DoE discussion; SPEC's list leaves it out, the report adds it.
- Beyond the paper (issue 13), after its claims: on Expt-1, Expt-2 and Expt-5, *RL tracks better
  than the best PI at equal valve travel*, the claim "RL tracks better" held against the
  tracking-wear front instead of the paper's PID (:func:`beats_front`; the comparison and its
  readings are :mod:`valve_torchrl.analysis.front_comparison`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from valve_torchrl import paper
from valve_torchrl.analysis.front_comparison import (
    CONSISTENCY_RTOL,
    FRONT_IAE_RATIO_MAX,
    NO_FRONT,
    FrontierRun,
    compare_with_front,
    front_missing,
)
from valve_torchrl.formatting import fmt_number

__all__ = [
    "AFFECTED_IAE_RATIO",
    "ALIKE_FACTOR",
    "CLAMP_LEVEL",
    "CLAMP_TOL",
    "FINDINGS",
    "FLAT_BAND_FRAC",
    "FLAT_TOP_MIN_SHARE",
    "FRONT_IAE_RATIO_MAX",
    "Finding",
    "LAG_MARGIN_S",
    "MAX_LAG_S",
    "PID",
    "RL",
    "TOP_QUANTILE",
    "TRACES",
    "VERDICTS",
    "beats_front",
    "evaluate_findings",
    "expt1_doe",
    "expt1_pid",
    "expt1_ripples",
    "expt1_rl",
    "expt6_pid_follows",
    "expt6_rl_clamp",
    "fmt_number",
    "noise_affects_alike",
    "noise_plant_input",
    "noise_reference",
    "tracking",
    "tracking_lag",
    "trace_summary",
    "valve_wear",
]

RL, PID = "ddpg", "pid"
VERDICTS = ("reproduced", "not reproduced", "mixed", "not run")

# ---------------------------------------------------------------------------- thresholds
#: Expt-1 settling times the paper reads off its figure, s (``valve_torchrl.paper``).
PAPER_PID_SETTLING_S = paper.PID_SETTLING_S
PAPER_RL_SETTLING_S = paper.RL_SETTLING_S
#: "About" a settling time: within this fraction of the paper's value (the paper reads its
#: times off a plot, and the settling time of a 2 % band moves a lot with small ripples).
SETTLING_REL_TOL = 0.4
#: A "large overshoot" is at least this, % (a second-order loop with damping ratio below 0.6).
PID_OVERSHOOT_MIN_PCT = 10.0
#: "Close to ideal damping" allows at most this overshoot, % (damping ratio above about 0.7).
RL_OVERSHOOT_MAX_PCT = 5.0
#: Expt-1's step, flow units (SPEC section 3: r = 100 from y0 = 0).
EXPT1_STEP = 100.0
#: "Ripples": RL's valve reversals are at least this multiple of the PID's.
RIPPLE_REVERSALS_RATIO = 2.0
#: "Small" ripples: RL's steady-state error stays within this fraction of the step (the 2 %
#: settling band of SPEC section 3).
RIPPLE_SS_ERROR_FRAC = 0.02
#: "RL tracks better": RL's IAE is at most this fraction of the PID's (5 % better at least, so
#: that a difference within noise between seeds is not called better tracking).
TRACKING_IAE_RATIO_MAX = 0.95
#: "PID lags": its best-alignment lag exceeds RL's by more than this, s (two agent samples).
LAG_MARGIN_S = 2.0
#: Largest lag searched by :func:`tracking_lag`, s: the benchmark's levels last 200 s, so a
#: longer shift would align the flow with the wrong level.
MAX_LAG_S = 200.0
#: Grid of the lag search, s (the agent's sample time).
LAG_STEP_S = 1.0
#: A disturbance "affects" a controller when its IAE grows by more than this factor over Expt-2.
AFFECTED_IAE_RATIO = 1.25
#: "Follows the noise": RL's IAE or valve-travel ratio to Expt-2 exceeds the PID's by this factor.
FOLLOW_FACTOR = 1.25
#: "Affected alike": the two IAE ratios to Expt-2 lie within this factor of each other.
ALIKE_FACTOR = 1.5
#: Expt-6: the level at which the paper's RL output clamps, and the tolerance of "about", flow.
CLAMP_LEVEL = paper.RL_CLAMP_LEVEL
CLAMP_TOL = 5.0
#: The flow's "top level" is this quantile of its samples: robust to the initial condition and to
#: a short spike, and equal to the clamp when the flow sits there for more than 5 % of the run.
TOP_QUANTILE = 0.95
#: A flat top: the flow lies within this fraction of its top level ...
FLAT_BAND_FRAC = 0.05
#: ... for at least this share of the run (the benchmark is above 35 for 90 % of the run, so a
#: clamped output sits at its maximum most of the time; one that tracks peaks for about 10 %).
FLAT_TOP_MIN_SHARE = 0.5
#: "PID follows": its maximum flow reaches at least this share of the reference's maximum.
FOLLOW_SHARE = 0.8
#: "Gentler on the valve in most experiments": the PID has less travel and fewer reversals in
#: more than this share of the experiments run with both controllers.
GENTLER_MAJORITY = 0.5

_OK, _NO, _UNCHECKED = "\u2713", "\u2717", "?"  # check marks in the evidence (? : not checked)


@dataclass(frozen=True)
class Finding:
    """One of the paper's claims judged on our numbers.

    Attributes
    ----------
    key : str
        Short identifier, e.g. ``"expt1_pid"``.
    claim : str
        The paper's claim in words.
    verdict : str
        One of :data:`VERDICTS`.
    evidence : str
        The numbers each check used, each check marked held (``✓``) or not (``✗``).
    rule : str
        The rule and its thresholds, in words.
    """

    key: str
    claim: str
    verdict: str
    evidence: str
    rule: str = ""


class _Missing(LookupError):
    """An input a rule needs is absent: the finding is ``not run``."""


def _get(metrics: Mapping | None, *keys: str, what: str = "") -> Any:
    """``metrics[k0][k1]...``; a missing (or null) step raises :class:`_Missing`."""
    node = metrics
    for k in keys:
        if not isinstance(node, Mapping) or node.get(k) is None:
            raise _Missing(what or "/".join(keys))
        node = node[k]
    return node


def _need(m: Mapping | None, experiment: str) -> Mapping:
    """The experiment's metrics, or :class:`_Missing` naming it."""
    if not isinstance(m, Mapping) or not m:
        raise _Missing(f"{experiment} not run")
    return m


def _ratio(a: float, b: float) -> float:
    return a / b if b else (math.inf if a else 1.0)


def _rule(key: str, claim: str, rule: str) -> Callable:
    """Wrap a function returning ``[(evidence, held), ...]`` into one returning a Finding.

    ``held`` None is a check that could not be made (its data absent): the claim is then at best
    ``mixed``, never ``reproduced`` on the checks that were made alone.
    """

    def wrap(fn: Callable[..., list[tuple[str, bool]]]) -> Callable[..., Finding]:
        @functools.wraps(fn)
        def judged(*args, **kwargs) -> Finding:
            try:
                checks = fn(*args, **kwargs)
            except _Missing as missing:
                return Finding(key, claim, "not run", f"no data: {missing}", rule)
            if not checks:
                return Finding(key, claim, "not run", "no data", rule)
            held = [ok for _, ok in checks]
            known = [ok for ok in held if ok is not None]
            verdict = ("not run" if not known else "reproduced" if all(ok is True for ok in held)
                       else "not reproduced" if not any(known) else "mixed")
            evidence = "; ".join(f"{text} {_UNCHECKED if ok is None else _OK if ok else _NO}" for text, ok in checks)
            return Finding(key, claim, verdict, evidence, rule)

        judged.key, judged.claim, judged.rule = key, claim, rule
        return judged

    return wrap


# -------------------------------------------------------------------- trace summaries
def tracking_lag(t: np.ndarray, reference: np.ndarray, y: np.ndarray, *, max_lag: float = MAX_LAG_S,
                 step: float = LAG_STEP_S) -> float:
    """The delay that best aligns the flow with the reference, s.

    Parameters
    ----------
    t, reference, y : np.ndarray
        Time (s), clean reference and measured flow, each shape ``(N,)``.
    max_lag, step : float, optional
        Search range ``[0, max_lag]`` and grid, s.

    Returns
    -------
    float
        ``argmin_tau mean |y(t) - r(t - tau)|`` over a common window ``t >= max_lag`` (so every
        candidate is scored on the same samples), after resampling onto a grid of ``step``.
    """
    grid = np.arange(t[0], t[-1] + 0.5 * step, step)
    r, yy = np.interp(grid, t, reference), np.interp(grid, t, y)
    k_max = min(int(round(max_lag / step)), grid.size - 2)
    if k_max < 1:
        return 0.0
    cost = [np.mean(np.abs(yy[k_max:] - r[k_max - k: grid.size - k])) for k in range(k_max + 1)]
    return float(np.argmin(cost) * step)


def trace_summary(trace: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, dict[str, float]]:
    """The curve-shape numbers the rules use, per controller of one ``trace.csv``.

    Parameters
    ----------
    trace : mapping
        ``{controller: {column: (N,) array}}`` as ``reporting.results.read_trace`` returns it
        (columns ``t``, ``reference``, ``y`` at least).

    Returns
    -------
    dict
        ``{controller: {y_max, y_top, r_max, r_mean, flat_top_share, lag_s, duration_s}}``: flow
        units (``y_top`` the :data:`TOP_QUANTILE` quantile of the flow), the share in [0, 1] of
        the samples within :data:`FLAT_BAND_FRAC` of ``y_top``, and s.
    """
    out = {}
    for ctrl, tr in trace.items():
        t, r, y = (np.asarray(tr[c], dtype=float) for c in ("t", "reference", "y"))
        y_top = float(np.quantile(y, TOP_QUANTILE))
        out[ctrl] = {
            "y_max": float(np.max(y)),
            "y_top": y_top,
            "r_max": float(np.max(r)),
            "r_mean": float(np.mean(r)),
            "flat_top_share": float(np.mean(np.abs(y - y_top) <= FLAT_BAND_FRAC * abs(y_top))),
            "lag_s": tracking_lag(t, r, y),
            "duration_s": float(t[-1] - t[0]),
        }
    return out


# ----------------------------------------------------------------------------- Expt-1
@_rule("expt1_pid", "Expt-1: the PID overshoots and settles in about 700 s",
       f"PID overshoot >= {PID_OVERSHOOT_MIN_PCT:g} %; PID settles within "
       f"{PAPER_PID_SETTLING_S:g} s ± {SETTLING_REL_TOL:.0%}")
def expt1_pid(m: Mapping) -> list[tuple[str, bool]]:
    """Expt-1, PID: a large overshoot and settling in about 700 s.

    Parameters
    ----------
    m : mapping
        ``expt1_constant/metrics.json``: ``{controller: {overshoot_pct, settling_time_s, ...}}``.
    """
    _need(m, "expt1_constant")
    os_pct = _get(m, PID, "overshoot_pct")
    ts = _get(m, PID, "settling_time_s")
    settled = m[PID].get("settled", True)
    return [
        (f"PID overshoot {fmt_number(os_pct)} %", os_pct >= PID_OVERSHOOT_MIN_PCT),
        (f"PID settling {fmt_number(ts)} s{'' if settled else ' (not settled)'} vs paper "
         f"{PAPER_PID_SETTLING_S:g} s", bool(settled) and _about(ts, PAPER_PID_SETTLING_S)),
    ]


def _about(value: float, paper: float) -> bool:
    return abs(value - paper) <= SETTLING_REL_TOL * paper


@_rule("expt1_rl", "Expt-1: RL settles in about 220 s, quicker than the PID, near ideally damped",
       f"RL settles within {PAPER_RL_SETTLING_S:g} s ± {SETTLING_REL_TOL:.0%} and before the PID; "
       f"RL overshoot <= {RL_OVERSHOOT_MAX_PCT:g} %")
def expt1_rl(m: Mapping) -> list[tuple[str, bool]]:
    """Expt-1, RL: settling in about 220 s, before the PID, with a small overshoot."""
    _need(m, "expt1_constant")
    ts = _get(m, RL, "settling_time_s")
    ts_pid = _get(m, PID, "settling_time_s")
    os_pct = _get(m, RL, "overshoot_pct")
    settled = m[RL].get("settled", True)
    return [
        (f"RL settling {fmt_number(ts)} s{'' if settled else ' (not settled)'} vs paper "
         f"{PAPER_RL_SETTLING_S:g} s", bool(settled) and _about(ts, PAPER_RL_SETTLING_S)),
        (f"RL {fmt_number(ts)} s vs PID {fmt_number(ts_pid)} s", bool(settled) and ts < ts_pid),
        (f"RL overshoot {fmt_number(os_pct)} %", os_pct <= RL_OVERSHOOT_MAX_PCT),
    ]


@_rule("expt1_ripples", "Expt-1: RL shows small ripples against the PID's smoother profile",
       f"RL valve reversals >= {RIPPLE_REVERSALS_RATIO:g} x PID's; RL control_tv > PID's; "
       f"RL ss_error <= {RIPPLE_SS_ERROR_FRAC:.0%} of the step")
def expt1_ripples(m: Mapping, step: float = EXPT1_STEP) -> list[tuple[str, bool]]:
    """Expt-1: RL's valve moves to and fro more than the PID's, yet stays in the settling band.

    Parameters
    ----------
    m : mapping
        ``expt1_constant/metrics.json``.
    step : float, optional
        ``|r - y0|`` of the run, flow units.
    """
    _need(m, "expt1_constant")
    rev, rev_pid = _get(m, RL, "valve_reversals"), _get(m, PID, "valve_reversals")
    tv, tv_pid = _get(m, RL, "control_tv"), _get(m, PID, "control_tv")
    ss = _get(m, RL, "ss_error")
    return [
        (f"valve reversals RL {fmt_number(rev)} vs PID {fmt_number(rev_pid)}",
         rev >= RIPPLE_REVERSALS_RATIO * max(rev_pid, 1)),
        (f"control_tv RL {fmt_number(tv)} vs PID {fmt_number(tv_pid)}", tv > tv_pid),
        (f"RL ss_error {fmt_number(ss)}", ss <= RIPPLE_SS_ERROR_FRAC * abs(step)),
    ]


_DOE_CASES = paper.experiment("expt1_doe").cases  # L_low_friction_low, ..., L_high_friction_high


@_rule("expt1_doe", "Expt-1 DoE: RL is smooth with delay and friction low; its oscillation comes "
       "mainly from the delay",
       "RL control_tv lowest in L_low_friction_low; main effect of the delay on RL control_tv "
       "> main effect of the friction")
def expt1_doe(m: Mapping) -> list[tuple[str, bool]]:
    """Expt-1 DoE: the 2x2 main effects of delay and friction on RL's command activity.

    Parameters
    ----------
    m : mapping
        ``expt1_doe/metrics.json``: ``{case: {controller: {...}}}``, the four cases of SPEC §3.
    """
    _need(m, "expt1_doe")
    tv = {c: _get(m, c, RL, "control_tv") for c in _DOE_CASES}
    delay = 0.5 * (tv["L_high_friction_low"] + tv["L_high_friction_high"]
                   - tv["L_low_friction_low"] - tv["L_low_friction_high"])
    friction = 0.5 * (tv["L_low_friction_high"] + tv["L_high_friction_high"]
                      - tv["L_low_friction_low"] - tv["L_high_friction_low"])
    low = tv["L_low_friction_low"]
    return [
        (f"RL control_tv {fmt_number(low)} with both low (others "
         f"{', '.join(fmt_number(tv[c]) for c in _DOE_CASES[1:])})", low <= min(tv.values())),
        (f"main effect on RL control_tv: delay {fmt_number(delay)}, friction {fmt_number(friction)}",
         delay > friction),
    ]


# ------------------------------------------------------------------------ Expt-2 and 5
def tracking(key: str, label: str, experiment: str) -> Callable[..., Finding]:
    """The rule "RL tracks better and the PID lags" for one experiment (Expt-2, Expt-5).

    Returns
    -------
    callable
        ``rule(metrics, trace=None) -> Finding``; `metrics` is ``{controller: {iae, ...}}`` and
        `trace` the experiment's :func:`trace_summary` (without it, the lag is not checked).
    """

    @_rule(key, f"{label}: RL tracks better (lower IAE) and the PID lags",
           f"RL IAE <= {TRACKING_IAE_RATIO_MAX:g} x PID IAE; PID lag > RL lag + {LAG_MARGIN_S:g} s "
           "(best-alignment lag of the flow behind the reference)")
    def rule(m: Mapping, trace: Mapping | None = None) -> list[tuple[str, bool]]:
        _need(m, experiment)
        iae, iae_pid = _get(m, RL, "iae"), _get(m, PID, "iae")
        checks = [(f"IAE RL {fmt_number(iae)} vs PID {fmt_number(iae_pid)}",
                   iae <= TRACKING_IAE_RATIO_MAX * iae_pid)]
        if trace is not None:
            lag, lag_pid = _get(trace, RL, "lag_s"), _get(trace, PID, "lag_s")
            checks.append((f"lag RL {fmt_number(lag)} s vs PID {fmt_number(lag_pid)} s",
                           lag_pid > lag + LAG_MARGIN_S))
        else:  # half the claim unchecked: at best mixed (it read "reproduced" on the IAE alone)
            checks.append(("lag not checked (no readable trace.csv)", None))
        return checks

    return rule


expt2_tracking = tracking("expt2_tracking", "Expt-2", "expt2_benchmark")
expt5_tracking = tracking("expt5_tracking", "Expt-5", "expt5_arbitrary")


# ------------------------------------------------------------------------------ noise
def _ratios(mx: Mapping, m2: Mapping, ctrl: str, key: str = "iae") -> tuple[float, str]:
    """``(ratio, text)`` of a controller's metric in an experiment to its Expt-2 value."""
    a, b = _get(mx, ctrl, key), _get(m2, ctrl, key, what=f"expt2_benchmark {ctrl} {key}")
    r = _ratio(a, b)
    return r, f"{'RL' if ctrl == RL else 'PID'} {key} x{fmt_number(r)} ({fmt_number(a)} vs {fmt_number(b)})"


@_rule("expt3a_noise_reference", "Expt-3a: the PID is barely affected while RL follows the noise",
       f"PID IAE ratio to Expt-2 <= {AFFECTED_IAE_RATIO:g}; RL's IAE or valve-travel ratio >= "
       f"{FOLLOW_FACTOR:g} x the PID's")
def noise_reference(m3a: Mapping, m2: Mapping) -> list[tuple[str, bool]]:
    """Expt-3a against Expt-2: the PID's IAE barely moves; RL's IAE or valve travel grows more.

    Parameters
    ----------
    m3a, m2 : mapping
        ``metrics.json`` of Expt-3a and Expt-2, ``{controller: {...}}``.
    """
    _need(m3a, "expt3a_noise_reference")
    _need(m2, "expt2_benchmark")
    r_pid, t_pid = _ratios(m3a, m2, PID)
    r_rl, t_rl = _ratios(m3a, m2, RL)
    v_pid, tv_pid = _ratios(m3a, m2, PID, "valve_travel")
    v_rl, tv_rl = _ratios(m3a, m2, RL, "valve_travel")
    follows = r_rl >= FOLLOW_FACTOR * r_pid or v_rl >= FOLLOW_FACTOR * v_pid
    return [(t_pid, r_pid <= AFFECTED_IAE_RATIO),
            (f"{t_rl}, {tv_rl} vs {tv_pid}", follows)]


@_rule("expt3b_noise_plant_input", "Expt-3b: the PID is affected and RL is not",
       f"PID IAE ratio to Expt-2 > {AFFECTED_IAE_RATIO:g}; RL IAE ratio <= {AFFECTED_IAE_RATIO:g}")
def noise_plant_input(m3b: Mapping, m2: Mapping) -> list[tuple[str, bool]]:
    """Expt-3b against Expt-2: the PID's IAE grows beyond the threshold, RL's does not."""
    _need(m3b, "expt3b_noise_plant_input")
    _need(m2, "expt2_benchmark")
    r_pid, t_pid = _ratios(m3b, m2, PID)
    r_rl, t_rl = _ratios(m3b, m2, RL)
    return [(t_pid, r_pid > AFFECTED_IAE_RATIO), (t_rl, r_rl <= AFFECTED_IAE_RATIO)]


def noise_affects_alike(key: str, label: str, experiment: str, *, rl_tracks_better: bool = False) -> Callable[..., Finding]:
    """The rule "both are affected alike" for one experiment (Expt-3c, Expt-4).

    Parameters
    ----------
    key, label, experiment : str
        The finding's key, the experiment's name in the claim, and its config name.
    rl_tracks_better : bool, optional
        Add the paper's Expt-4 remark that RL still tracks better (RL IAE < PID IAE).

    Returns
    -------
    callable
        ``rule(mx, m2) -> Finding`` over the experiment's and Expt-2's ``metrics.json``.
    """
    claim = f"{label}: both are affected alike" + (", RL still tracks better" if rl_tracks_better else "")
    text = (f"both IAE ratios to Expt-2 > {AFFECTED_IAE_RATIO:g}; the ratios within x{ALIKE_FACTOR:g}"
            + ("; RL IAE < PID IAE" if rl_tracks_better else ""))

    @_rule(key, claim, text)
    def rule(mx: Mapping, m2: Mapping) -> list[tuple[str, bool]]:
        _need(mx, experiment)
        _need(m2, "expt2_benchmark")
        r_pid, t_pid = _ratios(mx, m2, PID)
        r_rl, t_rl = _ratios(mx, m2, RL)
        spread = max(r_pid, r_rl) / min(r_pid, r_rl) if min(r_pid, r_rl) > 0 else math.inf
        checks = [(f"{t_pid}, {t_rl}", min(r_pid, r_rl) > AFFECTED_IAE_RATIO),
                  (f"ratios within x{fmt_number(spread)}", spread <= ALIKE_FACTOR)]
        if rl_tracks_better:
            iae, iae_pid = _get(mx, RL, "iae"), _get(mx, PID, "iae")
            checks.append((f"IAE RL {fmt_number(iae)} vs PID {fmt_number(iae_pid)}", iae < iae_pid))
        return checks

    return rule


expt3c_alike = noise_affects_alike("expt3c_noise_plant_output", "Expt-3c", "expt3c_noise_plant_output")
expt4_alike = noise_affects_alike("expt4_vibration", "Expt-4", "expt4_vibration", rl_tracks_better=True)


# ----------------------------------------------------------------------------- Expt-6
_EXPT6_CASES = paper.experiment("expt6_perturbation").cases  # benchmark, benchmark_low


@_rule("expt6_rl_clamp", "Expt-6: RL clamps at about 35 (on both references)",
       f"RL's top flow level ({TOP_QUANTILE:.0%} quantile) within {CLAMP_LEVEL:g} ± {CLAMP_TOL:g} "
       f"in each case; where the reference rises above the clamp, RL's flow within "
       f"{FLAT_BAND_FRAC:.0%} of that level for >= {FLAT_TOP_MIN_SHARE:.0%} of the run (a flat top)")
def expt6_rl_clamp(traces: Mapping[str, Mapping]) -> list[tuple[str, bool]]:
    """Expt-6: RL's flow tops out flat near 35, whatever the reference asks.

    Parameters
    ----------
    traces : mapping
        ``{case: trace_summary(...)}`` of the Expt-6 cases that ran (``benchmark``,
        ``benchmark_low``).
    """
    checks = []
    for case in _EXPT6_CASES:
        if case not in traces:
            continue
        s = _get(traces, case, RL, what=f"expt6 {case} RL trace")
        checks.append((f"{case}: RL top flow {fmt_number(s['y_top'])} (max {fmt_number(s['y_max'])})",
                       abs(s["y_top"] - CLAMP_LEVEL) <= CLAMP_TOL))
        if s["r_max"] > CLAMP_LEVEL + CLAMP_TOL:  # the clamp binds: a tracking loop would peak
            checks.append((f"{case}: RL at that level {s['flat_top_share']:.0%} of the run "
                           f"(reference max {fmt_number(s['r_max'])})",
                           s["flat_top_share"] >= FLAT_TOP_MIN_SHARE))
    if not checks:
        raise _Missing("expt6_perturbation not run")
    return checks


@_rule("expt6_pid_follows", "Expt-6: the PID follows the reference, with large error",
       f"PID max flow >= {FOLLOW_SHARE:.0%} of the reference max in each case; PID IAE per unit "
       f"mean reference > {AFFECTED_IAE_RATIO:g} x its Expt-2 value")
def expt6_pid_follows(m6: Mapping, traces: Mapping[str, Mapping], m2: Mapping,
                      trace2: Mapping) -> list[tuple[str, bool]]:
    """Expt-6: the PID's flow scales with the reference, but its error grows over Expt-2's.

    Parameters
    ----------
    m6 : mapping
        ``expt6_perturbation/metrics.json``, ``{case: {controller: {...}}}``.
    traces : mapping
        ``{case: trace_summary(...)}`` of Expt-6.
    m2, trace2 : mapping
        Expt-2's ``metrics.json`` and trace summary. The IAE is divided by the mean reference,
        so the lower-strength case compares with Expt-2 on the same footing.
    """
    m6 = _need(m6, "expt6_perturbation")
    iae2 = _get(m2, PID, "iae", what="expt2_benchmark PID iae")
    norm2 = iae2 / _get(trace2, PID, "r_mean", what="expt2_benchmark trace")
    checks = []
    for case in _EXPT6_CASES:
        if case not in traces and case not in m6:
            continue
        s = _get(traces, case, PID, what=f"expt6 {case} PID trace")
        iae = _get(m6, case, PID, "iae")
        ratio = _ratio(iae / s["r_mean"], norm2)
        checks.append((f"{case}: PID max flow {fmt_number(s['y_max'])} of reference max "
                       f"{fmt_number(s['r_max'])}", s["y_max"] >= FOLLOW_SHARE * s["r_max"]))
        checks.append((f"{case}: PID IAE {fmt_number(iae)}, x{fmt_number(ratio)} Expt-2's per unit "
                       "reference", ratio > AFFECTED_IAE_RATIO))
    if not checks:
        raise _Missing("expt6_perturbation cases not run")
    return checks


# ------------------------------------------------------------------------------ overall
def _cases(m: Mapping) -> list[Mapping]:
    """The per-case ``{controller: metrics}`` dicts of a ``metrics.json`` (one if single-case)."""
    single = any(isinstance(v, Mapping) and "iae" in v for v in m.values())
    return [m] if single else [v for v in m.values() if isinstance(v, Mapping)]


def _wear(m: Mapping, ctrl: str) -> tuple[float, float] | None:
    """``(valve_travel, valve_reversals)`` of a controller, summed over cases; None if absent."""
    travel = rev = 0.0
    for case in _cases(m):
        try:
            travel += _get(case, ctrl, "valve_travel")
            rev += _get(case, ctrl, "valve_reversals")
        except _Missing:
            return None
    return travel, rev


@_rule("overall_valve_wear", "Overall: the PID is gentler on the valve",
       f"PID valve travel and reversals both below RL's in more than {GENTLER_MAJORITY:.0%} of the "
       "experiments run with both (multi-case experiments summed over cases)")
def valve_wear(results: Mapping[str, Mapping | None]) -> list[tuple[str, bool]]:
    """Overall: in most experiments the PID moves the valve less and reverses it less often.

    Parameters
    ----------
    results : mapping
        ``{experiment: metrics.json content or None}``.

    Notes
    -----
    Two checks: the PID wins on both wear measures in a majority of experiments (the claim), and
    on at least one of them in a majority; both hold, neither, or only the weaker one (``mixed``).
    """
    both, either, names = [], [], []
    for name, m in results.items():
        if not isinstance(m, Mapping) or not m:
            continue
        w_pid, w_rl = _wear(m, PID), _wear(m, RL)
        if w_pid is None or w_rl is None:
            continue
        names.append(name)
        both.append(w_pid[0] < w_rl[0] and w_pid[1] < w_rl[1])
        either.append(w_pid[0] < w_rl[0] or w_pid[1] < w_rl[1])
    if not names:
        raise _Missing("no experiment with both pid and ddpg")
    n = len(names)
    gentler = [nm for nm, b in zip(names, both, strict=True) if b]
    return [
        (f"PID lower travel and reversals in {sum(both)}/{n} ({', '.join(gentler) or 'none'})",
         sum(both) > GENTLER_MAJORITY * n),
        (f"lower in at least one in {sum(either)}/{n}", sum(either) > GENTLER_MAJORITY * n),
    ]


# ------------------------------------------------------------- beyond the paper: the front
def beats_front(key: str, label: str, experiment: str) -> Callable[..., Finding]:
    """The rule "RL tracks better than the best PI at equal valve travel" for one experiment.

    The paper's "RL tracks better" held against the tracking-wear front of a frontier run instead
    of the paper's PID (issue 13). The comparison, the consistency check of the two runs and their
    readings are :func:`valve_torchrl.analysis.front_comparison.compare_with_front`.

    Returns
    -------
    callable
        ``rule(metrics, frontier=None) -> Finding``; `metrics` is the experiment's
        ``metrics.json`` (``{controller: {iae, valve_travel, ...}}``) and `frontier` its
        :class:`~valve_torchrl.analysis.front_comparison.FrontierRun` (None: not run).
    """

    @_rule(key, f"{label}: RL tracks better than the best PI at equal valve travel (beyond the paper: "
                "the tracking-wear front)",
           f"RL IAE <= {FRONT_IAE_RATIO_MAX:g} x the front's IAE at RL's valve travel (linear in "
           "log10(travel) between front members); the frontier run's PID equals the evaluation's to "
           f"{CONSISTENCY_RTOL:g} (the same experiment simulated)")
    def rule(m: Mapping, frontier: FrontierRun | None = None, missing: str | None = None) -> list[tuple[str, bool]]:
        _need(m, experiment)
        if frontier is None:  # ``missing``: why, when the file is on disk but was left out (front_missing)
            raise _Missing(missing or f"frontier/{experiment}/frontier.json missing")
        c = compare_with_front(m.get(RL), frontier, m.get(PID))
        if c["status"] is not None:
            raise _Missing(c["status"])
        needs = ("the front never reaches that IAE" if c["front_travel"] is None
                 else f"the front reaches that IAE at travel {fmt_number(c['front_travel'])}")
        return [(f"RL IAE {fmt_number(c['iae'])} at travel {fmt_number(c['valve_travel'])} vs the front's "
                 f"{fmt_number(c['front_iae'])} there (x{fmt_number(c['iae_ratio'])}); {needs}", c["beats"])]

    return rule


expt1_front = beats_front("expt1_front", "Expt-1", "expt1_constant")
expt2_front = beats_front("expt2_front", "Expt-2", "expt2_benchmark")
expt5_front = beats_front("expt5_front", "Expt-5", "expt5_arbitrary")


# --------------------------------------------------------------------------- registry
#: The traces whose shape the rules use (:func:`trace_summary` of ``eval/<key>/trace.csv``), keyed
#: ``experiment`` (single case) or ``experiment/case``.
TRACES = ("expt2_benchmark", "expt5_arbitrary", *(f"expt6_perturbation/{c}" for c in _EXPT6_CASES))


def _expt6_traces(traces: Mapping[str, Mapping]) -> dict[str, Mapping]:
    return {c: traces[f"expt6_perturbation/{c}"] for c in _EXPT6_CASES if f"expt6_perturbation/{c}" in traces}


def _problem(fronts: Mapping, experiment: str) -> str | None:
    """Why the frontier.json of ``experiment`` on disk was left out (``front_missing``), or None (no file)."""
    why = front_missing(fronts, experiment)
    return None if why == NO_FRONT else why


#: Every finding: the paper's claims in the paper's order, then the claims beyond the paper (the
#: tracking-wear front). Each entry is ``(rule, inputs)``, where ``inputs(results, traces, fronts)``
#: returns the rule's arguments from the experiments that ran (``{experiment: metrics.json}``, those
#: not run left out), the :data:`TRACES` summaries and the frontier runs (``{experiment:
#: FrontierRun}``). A new finding is one rule above and one entry here.
FINDINGS: tuple[tuple[Callable[..., Finding], Callable[[Mapping, Mapping, Mapping], tuple]], ...] = (
    (expt1_pid, lambda r, t, f: (r.get("expt1_constant"),)),
    (expt1_rl, lambda r, t, f: (r.get("expt1_constant"),)),
    (expt1_ripples, lambda r, t, f: (r.get("expt1_constant"),)),
    (expt1_doe, lambda r, t, f: (r.get("expt1_doe"),)),
    (expt2_tracking, lambda r, t, f: (r.get("expt2_benchmark"), t.get("expt2_benchmark"))),
    (expt5_tracking, lambda r, t, f: (r.get("expt5_arbitrary"), t.get("expt5_arbitrary"))),
    (noise_reference, lambda r, t, f: (r.get("expt3a_noise_reference"), r.get("expt2_benchmark"))),
    (noise_plant_input, lambda r, t, f: (r.get("expt3b_noise_plant_input"), r.get("expt2_benchmark"))),
    (expt3c_alike, lambda r, t, f: (r.get("expt3c_noise_plant_output"), r.get("expt2_benchmark"))),
    (expt4_alike, lambda r, t, f: (r.get("expt4_vibration"), r.get("expt2_benchmark"))),
    (expt6_rl_clamp, lambda r, t, f: (_expt6_traces(t),)),
    (expt6_pid_follows, lambda r, t, f: (r.get("expt6_perturbation"), _expt6_traces(t), r.get("expt2_benchmark"),
                                         t.get("expt2_benchmark"))),
    (valve_wear, lambda r, t, f: (r,)),
    (expt1_front, lambda r, t, f: (r.get("expt1_constant"), f.get("expt1_constant"), _problem(f, "expt1_constant"))),
    (expt2_front, lambda r, t, f: (r.get("expt2_benchmark"), f.get("expt2_benchmark"), _problem(f, "expt2_benchmark"))),
    (expt5_front, lambda r, t, f: (r.get("expt5_arbitrary"), f.get("expt5_arbitrary"), _problem(f, "expt5_arbitrary"))),
)


def evaluate_findings(results: Mapping[str, Mapping | None],
                      traces: Mapping[str, Mapping] | None = None,
                      fronts: Mapping[str, FrontierRun] | None = None) -> list[Finding]:
    """Every finding of :data:`FINDINGS`, in its order.

    Parameters
    ----------
    results : mapping
        ``{experiment: metrics.json content}``; a missing or None experiment was not run.
    traces : mapping, optional
        :func:`trace_summary` per trace of :data:`TRACES`.
    fronts : mapping, optional
        ``{experiment: FrontierRun}`` of the frontier runs (missing: the front rows are not run).

    Returns
    -------
    list of Finding
    """
    ran = {k: v for k, v in results.items() if v}
    traces = traces or {}
    fronts = fronts or {}
    return [rule(*inputs(ran, traces, fronts)) for rule, inputs in FINDINGS]
