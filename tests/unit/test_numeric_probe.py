"""The numeric probe: every numeric key of every schema at nan, inf, -inf, 0 and a negative value.

The keys are generated from the schemas (``config.ranges.numeric_keys``: every ``float``/``int``
field, their ``| None`` forms and lists, through nested schemas, ``curriculum.stages`` and every
controller kind's schema), so a field added to a schema is probed without editing this file. Each
app's config is composed once; each probe sets one value on a copy of the typed config and runs
the checks the app runs before anything else (validation only: nothing is simulated or trained).

What must hold, for every key:

- ``nan``, ``inf`` and ``-inf`` are refused with a ``ConfigError`` that starts with the key;
- 0 and -1 are refused, naming the key, exactly where the key's declared range excludes them, and
  are otherwise accepted, except for the rules of two keys listed in ``CROSS_KEY`` (by hand);
- nothing but a ``ConfigError`` ever comes out.

The declared ranges themselves are checked against SPEC and the issue (``EXPECTED``, by hand).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import typing

import pytest

from valve_torchrl.config import schemas
from valve_torchrl.config.paths import CONF_DIR
from valve_torchrl.config.ranges import FINITE, RANGES, NumericKey, numeric_keys
from valve_torchrl.controllers import CONTROLLERS
from valve_torchrl.registry import ConfigError

PROBES = (math.nan, math.inf, -math.inf, 0, -1)

# Each app: the overrides it is composed with (noise sources and a PRBS on, so that their keys hold
# values), the path of its typed config inside what ``app_cfg`` returns, and its checks.
APPS = {
    "train": ["curriculum=graded"],
    "evaluate": ["noise=vibration", "sim.dt=0.001"],
    "stability": ["controller=pid", "excitation=prbs"],
    "frontier": ["frontier.family=pid", "frontier.grid.Kd=[0.0]", "frontier.grid.tau_c=[10.0]"],
}


def _validate(app: str, plan) -> None:
    """What the app checks before anything runs."""
    if app == "train":
        from valve_torchrl.training.curriculum import plan_stages

        plan_stages(plan)
    elif app == "evaluate":
        from valve_torchrl.config import validate_evaluate

        for case in plan.cases:
            validate_evaluate(case.cfg, case.controllers)
    elif app == "stability":
        from valve_torchrl.stability_run import validate_stability

        validate_stability(plan, plan.controller)
    else:
        from valve_torchrl.frontier_evaluation import validate_frontier

        validate_frontier(plan.cfg)


def _typed(app: str, plan):
    """The typed app config inside the plan, the object the probe edits."""
    return {"train": lambda p: p.cfg, "evaluate": lambda p: p.cases[0].cfg, "stability": lambda p: p,
            "frontier": lambda p: p.cfg}[app](plan)


# Values a key's own range admits but a rule of two keys (or a list's shape) refuses:
# (key, value) -> the start of the error (value ``...``: any value the range admits). A vibration
# or a clip that the composed config leaves null is filled in by the probe.
VIBRATION = "sim.dt must be <= 0.002 s so that 100 Hz vibration is represented"
CROSS_KEY = {
    ("valve.fS", 0): "valve.fD must be <= valve.fS",
    ("noise.vibration.amplitudes", 0): VIBRATION,
    ("reward.clip", ...): "reward.clip must be null or [low, high] with low < high",
    ("prbs.high", 0): "prbs.high must be > prbs.low",
    ("prbs.start", 0): "prbs.start must be null or in [prbs.low, prbs.high]",
    ("controller.u", -1): "controller.u must be in [0, 100] (% open; valve.clip=false admits any)",
}
USED: set = set()


@pytest.fixture(scope="module")
def plans():
    """Each app's plan, composed once (``app_cfg`` composes per call; this is module-scoped)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from valve_torchrl.entry import to_typed

    out = {}
    for app, overrides in APPS.items():
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            out[app] = to_typed(app, compose(config_name=app, overrides=overrides))
    controllers = {}
    for option in sorted(p.stem for p in (CONF_DIR / "controller").glob("*.yaml")):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            controllers[option] = to_typed("evaluate", compose(config_name="evaluate", overrides=[f"controller={option}"]))
    GlobalHydra.instance().clear()
    return out, controllers


def _default_for(holder, name):
    """A fresh value for a field that is ``None`` in the composed config (a noise source, the stages)."""
    hints = typing.get_type_hints(type(holder))
    tp = hints[name]
    args = [a for a in typing.get_args(tp) if a is not type(None)] or [tp]
    inner = args[0]
    if dataclasses.is_dataclass(inner):
        return inner()
    if typing.get_origin(inner) is list:
        (elem,) = typing.get_args(inner)
        if dataclasses.is_dataclass(elem):
            return [elem()]
    return None


def _set(root, key: NumericKey, value) -> None:
    """Put ``value`` at ``key.path`` (element 0 of a list; a nested list's first element too)."""
    holder = root
    for step in key.path[:-1]:
        if isinstance(step, int):
            holder = holder[step]
            continue
        if getattr(holder, step) is None or getattr(holder, step) == []:
            setattr(holder, step, _default_for(holder, step))
        holder = getattr(holder, step)
    name = key.path[-1]
    if key.depth == 0:
        setattr(holder, name, value)
        return
    current = getattr(holder, name)
    if key.depth == 1:
        setattr(holder, name, [value, *current[1:]] if current else [value])
    else:  # a list of [t0, t1] windows
        setattr(holder, name, [[value, 1e3]])


def _keys(schema, prefix=""):
    return list(numeric_keys(schema, prefix))


def _outcome(app, plan):
    try:
        _validate(app, plan)
    except ConfigError as err:
        return str(err)
    return None


def _rule(key: NumericKey):
    rule = key.range or FINITE
    return dataclasses.replace(rule, integer=True) if key.kind is int else rule


def _probe(app: str, plan, keys: list[NumericKey], root_of, prefix: str) -> list[str]:
    """Run every probe; returns the failures, each a line naming the key, the value and what happened."""
    failures = []
    for key in keys:
        for raw in PROBES:
            value = raw if key.kind is int or not isinstance(raw, int) else float(raw)
            trial = copy.deepcopy(plan)
            _set(root_of(trial), key, value)
            name = f"{prefix}{key.key}"
            try:
                message = _outcome(app, trial)
            except Exception as err:  # anything but a ConfigError is a defect
                failures.append(f"{name}={value!r}: {type(err).__name__}: {err}")
                continue
            refused = not _rule(key).admits(value)
            if refused:
                if message is None or not message.startswith(f"{name} must be "):
                    failures.append(f"{name}={value!r}: expected a refusal naming it, got {message!r}")
            elif message is not None:
                entry = (name, value) if (name, value) in CROSS_KEY else (name, ...)
                cross = CROSS_KEY.get(entry)
                USED.add(entry)
                if cross is None or not message.startswith(cross):
                    failures.append(f"{name}={value!r}: its range admits it, but validation said {message!r}")
    return failures


@pytest.mark.parametrize("app", list(APPS))
def test_every_numeric_key_of_the_app_is_probed(app, plans):
    plan = plans[0][app]
    keys = _keys(type(_typed(app, plan)))
    assert len(keys) > 10
    failures = _probe(app, plan, keys, lambda p: _typed(app, p), "")
    assert not failures, "\n".join(failures)


def test_every_controller_kind_is_probed(plans):
    _, by_option = plans
    kinds = set()
    failures = []
    for plan in by_option.values():
        case = plan.cases[0]
        ctrl = case.cfg.controller
        kinds.add(ctrl.kind)
        keys = _keys(type(ctrl))
        failures += _probe("evaluate", plan, keys, lambda p: p.cases[0].cfg.controller, "controller.")
    assert kinds == set(CONTROLLERS.names())  # every registered kind has an option in conf/controller
    assert not failures, "\n".join(failures)


def _reachable() -> set[type]:
    """The schemas the probe reaches: the apps' and every controller kind's, and what they nest."""
    seen: set[type] = set()

    def walk(schema):
        if schema in seen:
            return
        seen.add(schema)
        for tp in typing.get_type_hints(schema).values():
            stack = [tp]
            while stack:
                t = stack.pop()
                if dataclasses.is_dataclass(t):
                    walk(t)
                stack.extend(typing.get_args(t))

    for schema in (schemas.TrainConfig, schemas.EvaluateConfig, schemas.StabilityConfig, schemas.FrontierConfig,
                   schemas.ReportConfig, *(CONTROLLERS.get(k).schema for k in CONTROLLERS.names()),
                   *schemas.ALGO_SCHEMAS.values()):  # algo=td3|sac: the train app's other options
        walk(schema)
    return seen


def test_every_cross_key_exception_is_needed():
    """Run after the probes (file order): an exception no probe meets would hide a loose rule."""
    if not USED:
        pytest.skip("the probes did not run")
    assert set(CROSS_KEY) <= USED, set(CROSS_KEY) - USED


def test_every_numeric_field_of_every_schema_declares_its_range():
    everything = {getattr(schemas, name) for name in schemas.__all__ if isinstance(getattr(schemas, name), type)}
    assert everything <= _reachable(), "schemas no app reaches (the probe would miss them)"
    missing = [f"{s.__name__}.{k.name}" for s in everything for k in numeric_keys(s) if k.range is None]
    assert not missing, f"declare their ranges in valve_torchrl/config/ranges.py RANGES: {missing}"
    for schema, table in RANGES.items():  # and no entry names a field that is gone
        names = {f.name for f in dataclasses.fields(schema)}
        assert set(table) <= names, (schema.__name__, set(table) - names)


# The ranges, against SPEC section 5 and the issue, by hand: key -> (0 allowed?, -1 allowed?).
EXPECTED = {
    "plant.k": (False, False), "plant.T": (False, False), "plant.L": (True, False),
    "valve.fS": (True, False), "valve.fD": (True, False), "sim.dt": (False, False), "sim.duration": (False, False),
    "agent.dt": (False, False), "agent.lr_actor": (False, False), "agent.lr_critic": (False, False),
    "agent.utd": (False, False), "agent.gamma": (True, False), "agent.tau": (False, False),
    "reward.scale": (False, False), "reward.penalty": (True, True), "exploration.sigma_pct": (True, False),
    "curriculum.budget_scale": (False, False), "train.validation_duration": (False, False),
    "train.episodes": (False, False), "env.num_envs": (False, False), "seed": (True, False),
}
EXPECTED_EVALUATE = {"reference.scale": (False, False), "reference.values": (True, False),
                     "noise.reference.mean": (True, True), "noise.reference.sigma": (True, False)}
EXPECTED_CONTROLLER = {"Kp": (True, True), "Kd": (True, True), "dt": (False, False), "N": (False, False)}


def test_the_declared_ranges_follow_the_spec():
    def admits(schema, key):
        (k,) = [k for k in numeric_keys(schema) if k.key == key]
        return _rule(k).admits(0), _rule(k).admits(-1.0 if k.kind is float else -1)

    for key, want in EXPECTED.items():
        assert admits(schemas.TrainConfig, key) == want, key
    for key, want in EXPECTED_EVALUATE.items():
        assert admits(schemas.EvaluateConfig, key) == want, key
    for key, want in EXPECTED_CONTROLLER.items():
        assert admits(schemas.PIDConfig, key) == want, key
