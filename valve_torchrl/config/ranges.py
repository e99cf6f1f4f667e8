"""The allowed range of every numeric key of every schema, declared once, and the check made from it.

``RANGES`` maps each schema (``config.schemas``) to the range of each of its numeric fields:
``float``, ``int``, their ``| None`` forms and lists of them (each value of a list obeys the
range). :func:`check_ranges` walks a typed config (the app's, a stage's, a controller's) and
refuses, naming the dotted key, any value that is not a finite number, not an integer where the
schema says ``int``, or outside its range. Every app calls it first, before anything runs
(``validation.validate_train``, ``validate_evaluate``, ``stability_run.validate_stability``,
``frontier_evaluation.validate_frontier``). Rules that involve two keys (``valve.fD <= valve.fS``,
a period that must be a multiple of ``sim.dt``) stay in ``config.validation``.

Why a table here and not ``field(metadata=...)`` beside each field in ``schemas.py``: several
branches add fields to the schemas at once, and a table in its own module keeps those edits apart.
:func:`numeric_keys` lists the numeric fields of a schema from its annotations, and the test suite
(``tests/unit/test_numeric_probe.py``) checks that every one has a range here and probes each at
``nan``, ``inf``, ``-inf``, 0 and a negative value. A numeric field with no range declared yet is
still checked for a finite value.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Union

from valve_torchrl.config.schemas import (
    ActionConfig,
    ActorConfig,
    AgentConfig,
    AnalysisConfig,
    CapaciConfig,
    CAPSConfig,
    CriticConfig,
    CurriculumConfig,
    EnvConfig,
    EstimationConfig,
    EvaluateConfig,
    ExplorationConfig,
    FrontierBoundsConfig,
    FrontierConfig,
    FrontierGridConfig,
    FrontierSpecConfig,
    GaussianConfig,
    GradeConfig,
    ModelOrderConfig,
    ObsConfig,
    OpenLoopConfig,
    PIDConfig,
    PlantConfig,
    PolicyControllerConfig,
    PRBSConfig,
    ReferenceConfig,
    RewardConfig,
    SACAlgoConfig,
    SimConfig,
    StabilityConfig,
    StageConfig,
    TD3AlgoConfig,
    TrainConfig,
    TrainLoopConfig,
    TunedPIConfig,
    ValveConfig,
    VibrationConfig,
)
from valve_torchrl.registry import ConfigError

__all__ = ["RANGES", "NumericKey", "Range", "check_numbers", "check_ranges", "check_value", "numeric_keys", "range_of"]


@dataclass(frozen=True)
class Range:
    """An interval of finite numbers, optionally of integers only.

    ``low``/``high`` are bounds (``None``: unbounded), closed unless ``low_open``/``high_open``;
    ``unit`` and ``why`` only explain the rule in messages.
    """

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False
    unit: str = ""
    why: str = ""

    def admits(self, value: Any) -> bool:
        """Whether ``value`` is a number of this range (a bool is not a number here)."""
        return self.problem(value) is None

    def problem(self, value: Any) -> str | None:
        """None if ``value`` is in range, else what is wrong: ``"number"`` or ``"range"``."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return "number"
        if self.integer and not isinstance(value, int):
            return "number"
        if not math.isfinite(value):
            return "number"
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return "range"
        if self.high is not None and (value >= self.high if self.high_open else value > self.high):
            return "range"
        return None

    def bounds_text(self) -> str:
        """``> 0 s``, ``in [0, 1)``, ``>= 1``, or ``""`` for any finite value."""
        unit = f" {self.unit}" if self.unit else ""
        if self.low is not None and self.high is not None:
            lo, hi = "(" if self.low_open else "[", ")" if self.high_open else "]"
            return f"in {lo}{self.low:g}, {self.high:g}{hi}{unit}"
        if self.low is not None:
            return f"{'>' if self.low_open else '>='} {self.low:g}{unit}"
        if self.high is not None:
            return f"{'<' if self.high_open else '<='} {self.high:g}{unit}"
        return ""

    def describe(self, problem: str, nullable: bool = False) -> str:
        """The rule as the error states it, for a value with ``problem``."""
        bounds = self.bounds_text()
        if problem == "number":
            kind = "an integer" if self.integer else "a finite number"
            text = f"{kind} {bounds}".rstrip()
        else:
            text = bounds
        if self.why:
            text += f" ({self.why})"
        return text + (" or null" if nullable else "")


# ----------------------------------------------------------------------- building blocks
def gt(low: float, unit: str = "", why: str = "") -> Range:
    return Range(low=low, low_open=True, unit=unit, why=why)


def ge(low: float, unit: str = "", why: str = "") -> Range:
    return Range(low=low, unit=unit, why=why)


def between(low: float, high: float, *, low_open: bool = False, high_open: bool = False, unit: str = "",
            why: str = "") -> Range:
    return Range(low=low, high=high, low_open=low_open, high_open=high_open, unit=unit, why=why)


def count(low: int = 1, why: str = "") -> Range:
    """An integer ``>= low``."""
    return Range(low=low, integer=True, why=why)


FINITE = Range()  # any finite number
SECONDS = gt(0, "s")
FLOW = ge(0, why="flow units")
SEED = Range(low=0, high=2**32, high_open=True, integer=True)
WEAR = ge(0, why="a wear cost, subtracted; 0: off")

#: Schema -> numeric field -> its range. A subclass inherits its bases' entries (``CapaciConfig``).
RANGES: dict[type, dict[str, Range]] = {
    PlantConfig: {"k": gt(0, why="flow per % open"), "T": SECONDS, "L": ge(0, "s")},
    ValveConfig: {"fS": ge(0, why="% of travel"), "fD": ge(0, why="% of travel")},
    GradeConfig: {"L": ge(0, "s"), "friction": ge(0, why="a fraction of the nominal friction"),
                  "episodes": count(1)},
    SimConfig: {"dt": SECONDS, "duration": SECONDS, "y0": FLOW, "segment_steps": count(1), "trace_dt": SECONDS},
    GaussianConfig: {"mean": FINITE, "sigma": ge(0), "rate_hz": gt(0, "Hz")},
    VibrationConfig: {"amplitudes": FLOW, "f_min_hz": gt(0, "Hz"), "f_max_hz": gt(0, "Hz")},
    ReferenceConfig: {"times": ge(0, "s"), "values": FLOW,
                      "scale": gt(0, why="a factor on the reference's values")},
    # controllers
    PIDConfig: {"Kp": FINITE, "Ki": FINITE, "Kd": FINITE, "N": gt(0, "1/s", "the derivative filter"),
                "dt": SECONDS, "u_min": FINITE, "u_max": FINITE},
    # Any finite command in %: under valve.clip=true the valve clips it to [0, 100]; the author's
    # reading (valve.clip=false) lets a command past the travel through, and the tests drive it there.
    OpenLoopConfig: {"u": FINITE, "dt": SECONDS},
    PolicyControllerConfig: {"dt": SECONDS},
    CapaciConfig: {"fS_hat": ge(0, why="%"), "fD_hat": ge(0, why="%"), "k_hat": gt(0, why="flow per % open"),
                   "a": gt(1, why="the first move must exceed fS_hat"), "rest_window_s": SECONDS,
                   "rest_tol": FLOW, "e_tol": FLOW, "release_tol": FLOW},
    TunedPIConfig: {"tau_c": gt(0, "s", "the desired closed-loop time constant"),
                    "k": gt(0, why="flow per % open"), "T": SECONDS, "L": ge(0, "s"),
                    "N": gt(0, "1/s", "the derivative filter"), "dt": SECONDS, "u_min": FINITE, "u_max": FINITE},
    # training
    RewardConfig: {"delta": gt(0, why="flow units"), "lam": gt(0, why="flow units"), "e_scale": gt(0, why="flow units"),
                   "penalty": FINITE, "max_flow": gt(0, why="flow units"), "min_flow": FINITE,
                   "travel_weight": WEAR, "reversal_weight": WEAR,
                   "command_weight": WEAR,
                   "travel_budget": gt(0, why="% of valve travel per agent step; null: off"),
                   "travel_dual_lr": gt(0, why="the multiplier's step, weight per %/step of excess"),
                   "deadband": ge(0, why="flow units; 0: off"), "scale": gt(0), "clip": FINITE},
    EnvConfig: {"num_envs": count(1), "episode_steps": count(1), "reference_base": FLOW, "reference_high": count(1),
                "obs_loc": FINITE, "obs_scale": gt(0)},
    ActorConfig: {"hidden": count(1, "layer widths")},
    CriticConfig: {"state_cells": count(1, "layer widths"), "action_cells": count(1)},
    AgentConfig: {"dt": SECONDS, "gamma": between(0, 1, high_open=True), "batch_size": count(1),
                  "lr_actor": gt(0), "lr_critic": gt(0), "tau": between(0, 1, low_open=True),
                  "buffer_size": count(1), "grad_clip": gt(0), "utd": gt(0, why="updates per collected frame"),
                  "collect_steps": count(1), "warmup_frames": count(0)},
    ObsConfig: {"k": count(1, "past (y, u) pairs")},
    ActionConfig: {"delta_max": gt(0, why="% of travel per agent step"),
                   "tau_c": gt(0, "s", "the residual PI's closed-loop time constant")},
    CAPSConfig: {"lambda_t": ge(0, why="0: off"), "lambda_s": ge(0, why="0: off"),
                 "sigma_s": ge(0, why="normalised observation units")},
    TD3AlgoConfig: {"policy_noise": ge(0, why="action units"), "noise_clip": ge(0, why="action units"),
                    "policy_delay": count(1, "updates")},
    SACAlgoConfig: {"alpha_init": gt(0), "target_entropy": FINITE, "lr_alpha": gt(0)},
    ExplorationConfig: {"sigma_pct": ge(0, why="% of travel"), "theta": ge(0, "1/s"),
                        "decay": between(0, 1, high_open=True, why="per agent step")},
    StageConfig: {"episodes": count(1), "promote_at": FINITE},
    CurriculumConfig: {"budget_scale": gt(0), "promote_window": count(1, "episodes")},
    TrainLoopConfig: {"episodes": count(1), "checkpoint_every": count(1, "episodes"),
                      "validate_every": count(1, "episodes"), "validation_y0": FLOW, "validation_r": FLOW,
                      "validation_duration": SECONDS, "keep_at": FINITE, "keep_stop_at": FINITE,
                      "keep_window": count(1, "episodes"), "agents": count(1, "agents in one process")},
    TrainConfig: {"seed": SEED, "threads": count(1)},
    EvaluateConfig: {"seed": SEED, "zooms": ge(0, "s")},
    # stability
    PRBSConfig: {"low": FLOW, "high": FLOW, "min_dwell": SECONDS, "max_dwell": SECONDS, "start": FLOW, "seed": SEED},
    ModelOrderConfig: {"n_poles": count(1), "n_zeros": count(0), "iodelay": ge(0, "s")},
    EstimationConfig: {"sample_dt": SECONDS},
    AnalysisConfig: {"pade_order": count(1), "integrator_tol": ge(0, why="0: off"), "step_duration": SECONDS},
    StabilityConfig: {"seed": SEED},
    # frontier
    FrontierGridConfig: {"Kp": ge(0, why="a PI/PID family forbids negative proportional gains"),
                         "Ki": gt(0, why="the loop starts at rest with the integral carrying the command"),
                         "Kd": FINITE, "tau_c": gt(0, "s", "the SIMC closed-loop time constant")},
    FrontierBoundsConfig: {"Kp": gt(0, why="sampled in log space"), "Ki": gt(0, why="sampled in log space"),
                           "Kd": FINITE, "tau_c": gt(0, "s", "sampled in log space")},
    FrontierSpecConfig: {"samples": count(1, "null: the grid"), "N": gt(0, "1/s"),
                         "simc_tau_c": gt(0, "s", "the SIMC closed-loop time constant"), "max_elements": count(1)},
    FrontierConfig: {"seed": SEED, "threads": count(1), "zooms": ge(0, "s")},
}


def range_of(schema: type, name: str) -> Range | None:
    """The declared range of field ``name`` of ``schema`` (searching its bases), or None."""
    for cls in schema.__mro__:
        if name in RANGES.get(cls, {}):
            return RANGES[cls][name]
    return None


# ------------------------------------------------------------------ schema annotations
def _unwrap_optional(tp) -> tuple[Any, bool]:
    """``(T, True)`` for ``T | None``, else ``(tp, False)``."""
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


def _scalar_kind(tp) -> tuple[type | None, int]:
    """``(int or float, list depth)`` of a numeric annotation, else ``(None, 0)``."""
    depth = 0
    tp, _ = _unwrap_optional(tp)
    while typing.get_origin(tp) is list:
        (tp,) = typing.get_args(tp) or (Any,)
        tp, _ = _unwrap_optional(tp)
        depth += 1
    return (tp if tp in (int, float) else None), depth


@dataclass(frozen=True)
class NumericKey:
    """A numeric field reached from an app schema: its dotted ``key`` and what the schema says of it.

    ``path`` holds attribute names and list indices (``("curriculum", "stages", 0, "episodes")``);
    ``depth`` is the list nesting of the value (0: a number, 1: a list of numbers, ...).
    """

    key: str
    path: tuple
    schema: type
    name: str
    kind: type
    depth: int
    nullable: bool
    range: Range | None


def numeric_keys(schema: type, prefix: str = "", path: tuple = ()) -> Iterator[NumericKey]:
    """Every numeric field reachable from ``schema``, through nested schemas and lists of them.

    Fields typed ``Any`` (an app's ``controller``, ``agent.sampler``) are not followed: a
    controller option is typed by its kind's schema (``controllers.CONTROLLERS``), walked on its own.
    """
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        tp, nullable = _unwrap_optional(hints[f.name])
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(tp):
            yield from numeric_keys(tp, f"{key}.", (*path, f.name))
            continue
        if typing.get_origin(tp) is list:
            (inner,) = typing.get_args(tp) or (Any,)
            if dataclasses.is_dataclass(inner):
                yield from numeric_keys(inner, f"{key}[0].", (*path, f.name, 0))
                continue
        kind, depth = _scalar_kind(tp)
        if kind is not None:
            yield NumericKey(key, (*path, f.name), schema, f.name, kind, depth, nullable, range_of(schema, f.name))


# ------------------------------------------------------------------------------- check
def _fail(key: str, rule: Range, problem: str, value, nullable: bool, index: tuple[int, ...] = ()) -> None:
    if index:
        at = str(index[0]) if len(index) == 1 else "".join(f"[{i}]" for i in index)
        raise ConfigError(f"{key} must be {rule.describe(problem)}, got {value!r} at index {at}")
    raise ConfigError(f"{key} must be {rule.describe(problem, nullable)}, got {value!r}")


def _check_value(key: str, value, rule: Range, nullable: bool, index: tuple[int, ...] = ()) -> None:
    if isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_value(key, v, rule, nullable, (*index, i))
        return
    problem = rule.problem(value)
    if problem is not None:
        _fail(key, rule, problem, value, nullable, index)


def check_value(key: str, value, rule: Range | None, nullable: bool = False) -> None:
    """Refuse ``value`` (a number or a list of them) unless ``rule`` admits it, naming ``key``."""
    _check_value(key, value, rule or FINITE, nullable)


def _check_free(key: str, value) -> None:
    """A mapping without a schema (``agent.sampler``): its numbers must be finite."""
    if isinstance(value, Mapping):
        for k, v in value.items():
            _check_free(f"{key}.{k}", v)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_free(f"{key}[{i}]", v)
    elif isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{key} must be a finite number, got {value!r}")


def check_ranges(cfg, prefix: str = "") -> None:
    """Refuse the first numeric value of the typed config ``cfg`` that ``RANGES`` does not admit.

    Parameters
    ----------
    cfg : dataclass instance
        A typed config (an app's, a stage's or a controller's), walked through its nested
        schemas, lists of schemas (``curriculum.stages``) and typed controllers.
    prefix : str
        The dotted key of ``cfg`` itself (``"controller."`` for a controller option).

    Raises
    ------
    ConfigError
        Naming the dotted key, the allowed range and the value.
    """
    schema = type(cfg)
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        key = f"{prefix}{f.name}"
        if value is None:
            continue
        if dataclasses.is_dataclass(value):
            check_ranges(value, f"{key}.")
            continue
        if isinstance(value, list) and value and all(dataclasses.is_dataclass(v) for v in value):
            for i, v in enumerate(value):
                check_ranges(v, f"{key}[{i}].")
            continue
        tp, nullable = _unwrap_optional(hints[f.name])
        kind, _ = _scalar_kind(tp)
        if kind is None:
            if isinstance(value, Mapping | list):
                _check_free(key, value)
            continue
        rule = range_of(schema, f.name) or FINITE
        if kind is int and not rule.integer:
            rule = dataclasses.replace(rule, integer=True)
        _check_value(key, value, rule, nullable)


def check_numbers(cfg) -> None:
    """:func:`check_ranges` of an app's config, its ``grade`` first (``plant.L`` and ``valve.fS`` follow it)."""
    grade = getattr(cfg, "grade", None)
    if grade is not None:
        check_ranges(grade, "grade.")
    check_ranges(cfg)
