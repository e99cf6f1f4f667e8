"""The apps' side of the config boundary: Hydra's composed ``DictConfig`` in, typed configs out.

The apps (``train``, ``evaluate``, ``stability``, ``report``, ``frontier``) call these functions and hand
the result to the library, which takes dataclasses only. Two things need Hydra's composition
beyond the one config the app was given, and are done here, inside the running app, through
Hydra's compose API (never by reading ``conf/`` by path):

- **curriculum stages**: each stage's grade option (``curriculum.stages[i].grade``) is composed
  and put in place of the run's ``grade``; the run's config is then resolved again, so every key
  that follows the grade through an interpolation (``plant.L: ${grade.L}``, ``valve.fS``,
  ``valve.fD``) follows the stage's grade, and a key given on the command line (``valve.fS=2``,
  ``plant.L=1``) keeps its value **in every stage**;
- **several controllers** (``controllers=[pid,ddpg,capaci]``, the frontier's ``frontier.named``):
  each option is composed and resolved against the run's (or the case's) config, as the
  ``controller=`` option is.

Outside a Hydra app (tests, benchmarks), call these inside one of Hydra's initialize contexts
(the tests' ``app_cfg`` fixture does).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

from hydra import compose
from hydra.errors import MissingConfigException
from omegaconf import DictConfig, OmegaConf, open_dict

from valve_torchrl.config import ConfigError, ReportConfig, StabilityConfig, TrainConfig
from valve_torchrl.config.compare import flatten
from valve_torchrl.controllers import controller_config
from valve_torchrl.evaluation import EvaluationCase, EvaluationPlan
from valve_torchrl.frontier_evaluation import FrontierPlan
from valve_torchrl.training.plan import AgentRun, TrainPlan, agent_points

__all__ = ["agent_config", "check_app_reading", "check_reading_keeps_choices", "evaluation_plan", "frontier_plan", "load_option",
           "refuse_unknown_keys", "report_config", "stability_config", "to_typed", "train_plan"]


def load_option(group: str, name: str, key: str) -> DictConfig:
    """The unresolved config of option ``name`` of ``group``, as the running app composes it.

    ``key`` names the config key that asked for it in the error of an unknown option.
    """
    try:  # the option alone on an empty primary config: its own defaults list resolved, nothing else
        composed = compose(config_name=None, overrides=[f"+{group}={name}"])
    except MissingConfigException as err:
        options = [o for o in (err.options or []) if not o.startswith("base_")]
        raise ConfigError(f"{key}: unknown {group} {name!r}; options are {options}") from None
    return OmegaConf.select(composed, group.replace("/", "."))


def refuse_unknown_keys(cfg: DictConfig) -> None:
    """Refuse a key that no schema has, naming it: Hydra's ``+key=value`` adds a key to a typed
    node, so a misspelled ``+agent.lr_actr=0.1`` would compose, pass every check and train with
    ``agent.lr_actor`` unchanged. The nodes checked are those typed by a dataclass schema; an open
    node (a ``dict`` field: ``agent.sampler``'s keyword arguments, ``train.axes``) takes any key."""
    unknown: list[str] = []

    def walk(node: DictConfig, path: str) -> None:
        schema = OmegaConf.get_type(node)
        fields = {f.name for f in dataclasses.fields(schema)} if dataclasses.is_dataclass(schema) else None
        for key in node.keys():
            where = f"{path}.{key}" if path else str(key)
            if fields is not None and key not in fields:
                unknown.append(where)
                continue
            child = node._get_node(key)
            if isinstance(child, DictConfig) and not child._is_none() and not child._is_missing():
                walk(child, where)

    walk(cfg, "")
    if unknown:
        raise ConfigError(f"unknown config key(s) {unknown}: no schema has them (a '+key=value' adds a key; "
                          "check its spelling against the config groups, README 'Config groups and keys')")


def _composed_alone(override: str) -> dict[str, Any]:
    """The flat, unresolved config of one ``+group=option`` composed on an empty primary config."""
    return flatten(OmegaConf.to_container(compose(config_name=None, overrides=[override]), resolve=False))


def _inert(cfg: DictConfig, key: str) -> bool:
    """Whether the run ignores ``key``: the noise keys of ``exploration.kind=none`` (``algo=sac``'s
    default). A reading's noise settings on a run without noise change nothing, so they are no
    conflict."""
    return key.startswith("exploration.") and key != "exploration.kind" and cfg.exploration.get("kind") == "none"


def check_reading_keeps_choices(cfg: DictConfig, config_name: str, choices: dict, task: list[str]) -> None:
    """Refuse a group option whose keys the reading silently replaces.

    ``reading`` (and the train app's ``reading/train``) come after the other groups in the
    defaults list, so that a reading's keys replace the default options' (``agent.actor.head``,
    ``reward.kind``, ...). An option chosen instead of the default (``reward=discrete`` on the
    command line, or an ``override /group:`` in a recipe's or an algorithm's defaults list) comes
    in the same place, so the reading would replace what that choice sets as well:
    ``reward=discrete reading=author_code`` would train ``reward.kind=hybrid_max``.

    **Decision:** it is an error, naming the key and the remedy (the key on the command line,
    which Hydra applies after every group), when a key

    - is set by the chosen option differently from the group's default option,
    - is also set by the reading,
    - is not on the command line itself (a key given there is what the user asked for), and
    - is not ignored by the run (:func:`_inert`).

    Keys the choice leaves at the default option's value (``reward=discrete`` does not change
    ``reward.max_flow``) take the reading's value, as they would with the default option.

    ``choices`` is Hydra's ``runtime.choices``, ``task`` its ``overrides.task``, of the run.
    """
    reading = choices.get("reading")
    if reading is None:
        return
    from hydra.core.override_parser.overrides_parser import OverridesParser

    readings = [f"reading={reading}"] + ([f"reading/train={choices['reading/train']}"]
                                         if choices.get("reading/train") else [])
    set_by_reading: dict[str, tuple[Any, str]] = {}  # key -> (value, the reading option that sets it)
    for option in readings:
        set_by_reading.update({k: (v, option) for k, v in _composed_alone("+" + option).items()})
    defaults = dict(compose(config_name=config_name, overrides=[], return_hydra_config=True).hydra.runtime.choices)
    parsed = OverridesParser.create().parse_overrides(list(task))
    on_command_line = {o.key_or_group for o in parsed if o.key_or_group in choices}
    given = {o.key_or_group for o in parsed if o.key_or_group not in choices}  # plain keys of the command line
    for g in on_command_line:
        # the option this run would have without the command line's choice of it: under algo=sac the
        # default exploration is none, so exploration=ou there is a choice, though ou is the config's default
        if any(k.startswith(g.replace("/", ".") + ".") for k in set_by_reading) and not g.startswith(("reading", "hydra/")):
            rest = [t for t, o in zip(task, parsed, strict=True) if o.key_or_group != g]
            defaults[g] = compose(config_name=config_name, overrides=rest, return_hydra_config=True).hydra.runtime.choices.get(g)
    chosen = {g: v for g, v in choices.items() if isinstance(v, str) and defaults.get(g) not in (None, v)
              and not g.startswith(("reading", "hydra/"))}
    final = flatten(OmegaConf.to_container(cfg, resolve=False))
    for group, option in sorted(chosen.items()):
        package = group.replace("/", ".")
        if not any(k.startswith(package + ".") for k in set_by_reading):
            continue
        mine = _composed_alone(f"+{group}={option}")
        default = _composed_alone(f"+{group}={defaults[group]}")
        for key in sorted(k for k in mine if k.startswith(package + ".") and k in set_by_reading):
            if mine[key] == default.get(key) or final.get(key) == mine[key] or key in given or _inert(cfg, key):
                continue
            value, source = set_by_reading[key]
            raise ConfigError(
                f"{group}={option} sets {key}={mine[key]}, but {source} sets {key}={value} after the "
                f"groups, so the run would use {key}={final.get(key)}. Pass the key on the command line "
                f"too ({group}={option} {key}={mine[key]}): a key given there applies after every group.")


def check_app_reading(cfg: DictConfig) -> None:
    """:func:`check_reading_keeps_choices` for the running Hydra app's ``cfg``."""
    from hydra.core.hydra_config import HydraConfig

    hc = HydraConfig.get()
    check_reading_keeps_choices(cfg, hc.job.config_name, dict(hc.runtime.choices), list(hc.overrides.task))


# ----------------------------------------------------------------------------------- train
def train_plan(cfg: DictConfig) -> TrainPlan:
    """The typed run and, for a curriculum, each stage's typed config (see the module doc).

    With ``train.agents`` > 1 or ``train.axes``, ``agents`` holds each agent's plan: the plan of
    its separate run, whose config is the run's with the agent's ``seed`` and axis values,
    ``train.agents=1`` and no axes (``training.plan.agent_points``).
    """
    refuse_unknown_keys(cfg)
    points = agent_points(cfg.train.agents, OmegaConf.to_container(cfg.train.axes), cfg.seed)
    if len(points) == 1 and not cfg.train.axes:
        return _train_plan(cfg)
    grades: dict[str, DictConfig] = {}  # each grade composed once for all agents (a compose is ~0.2 s)
    runs = [_agent_run(cfg, i, point, grades) for i, point in enumerate(points)]
    if len(runs) == 1:  # one point of an axis: a plain run with its values
        return runs[0].plan
    plan = _train_plan(cfg, grades)
    plan.agents = runs
    return plan


def agent_config(cfg: DictConfig, values: dict) -> DictConfig:
    """The config of one agent's separate run: ``cfg`` with its ``values``, one agent, no axes."""
    agent_cfg = copy.deepcopy(cfg)
    with open_dict(agent_cfg):
        for key, value in values.items():
            OmegaConf.update(agent_cfg, key, value, merge=False)
        agent_cfg.train.agents = 1
        agent_cfg.train.axes = {}
    return agent_cfg


def _agent_run(cfg: DictConfig, index: int, point: dict, grades: dict[str, DictConfig]) -> AgentRun:
    agent_cfg = agent_config(cfg, point)
    name = f"{index}_" + "+".join(f"{key}:{value!r}" for key, value in sorted(point.items()))
    return AgentRun(index=index, name=name, values=dict(point), plan=_train_plan(agent_cfg, grades))


def _train_plan(cfg: DictConfig, grades: dict[str, DictConfig] | None = None) -> TrainPlan:
    """``grades``: the grade options composed so far (name -> unresolved config), shared by the
    plans of a run's agents; each stage takes a copy."""
    grades = {} if grades is None else grades
    typed: TrainConfig = OmegaConf.to_object(cfg)
    stages = cfg.curriculum.stages
    if stages is None:
        stage_cfgs = [typed]
    else:
        stage_cfgs = []
        for i, stage in enumerate(stages):
            staged = copy.deepcopy(cfg)  # deep: interpolations resolve against the copy's own grade
            if stage.grade not in grades:
                grades[stage.grade] = load_option("grade", stage.grade, f"curriculum.stages[{i}].grade")
            staged.grade = copy.deepcopy(grades[stage.grade])
            stage_cfgs.append(OmegaConf.to_object(staged))
    return TrainPlan(cfg=typed, stage_cfgs=stage_cfgs, resolved=OmegaConf.to_container(cfg, resolve=True))


# -------------------------------------------------------------------------------- evaluate
def _resolved_controller(cfg: DictConfig, node: DictConfig):
    """A controller option's ``node``, typed, its interpolations (``${sim.dt}``, ...) resolved in ``cfg``."""
    work = copy.deepcopy(cfg)
    with open_dict(work):
        work.controller = node
    return controller_config(OmegaConf.to_container(work.controller, resolve=True))


def _controllers(cfg: DictConfig) -> dict[str, Any]:
    """``name -> typed controller config`` of every controller to run, the composed one included."""
    names = list(cfg.controllers) if cfg.get("controllers") else [cfg.controller.name]
    if len(set(names)) != len(names):
        raise ConfigError(f"controllers: each controller may appear once, got {names}")
    out = {}
    for name in names:
        if cfg.controller is not None and name == cfg.controller.name:  # with the command line's overrides
            out[name] = controller_config(OmegaConf.to_container(cfg.controller, resolve=True))
        else:
            out[name] = _resolved_controller(cfg, load_option("controller", name, "controllers"))
    return out


def _case(cfg: DictConfig, name: str) -> EvaluationCase:
    controllers = _controllers(cfg)
    typed = OmegaConf.to_object(cfg)
    if cfg.controller is not None:  # the composed one, typed, whether it runs or not
        typed.controller = controllers.get(cfg.controller.name) or controller_config(typed.controller)
    return EvaluationCase(name=name, cfg=typed, controllers=controllers)


def evaluation_plan(cfg: DictConfig) -> EvaluationPlan:
    """Every case of an evaluation config, typed, each with its controllers."""
    refuse_unknown_keys(cfg)
    cases = OmegaConf.to_container(cfg.cases) if cfg.get("cases") else {}
    if not cases:
        return EvaluationPlan(experiment=cfg.experiment, cases=[_case(cfg, cfg.experiment)], multi_case=False,
                              figures=bool(cfg.figures))
    planned = []
    for case, dotlist in cases.items():
        case_cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist(list(dotlist)))
        with open_dict(case_cfg):
            case_cfg.cases = {}
        planned.append(_case(case_cfg, case))
    return EvaluationPlan(experiment=cfg.experiment, cases=planned, multi_case=True, figures=bool(cfg.figures))


# -------------------------------------------------------------------------------- frontier
def frontier_plan(cfg: DictConfig) -> FrontierPlan:
    """The typed frontier config and its ``frontier.named`` controller options (not ddpg: a
    policy is overlaid through ``policies=[...]``)."""
    refuse_unknown_keys(cfg)
    named = {}
    for i, name in enumerate(cfg.frontier.named):
        key = f"frontier.named[{i}]"
        node = load_option("controller", name, key)
        if node.get("kind") == "policy":
            raise ConfigError(f"{key} must be a controller option other than ddpg (pass policies=[...] for "
                              f"those), got {name!r}")
        named[name] = _resolved_controller(cfg, node)
    return FrontierPlan(cfg=OmegaConf.to_object(cfg), named=named)


# ------------------------------------------------------------------------ stability, report
def stability_config(cfg: DictConfig) -> StabilityConfig:
    """The typed stability config, its ``controller`` typed by its kind."""
    refuse_unknown_keys(cfg)
    typed: StabilityConfig = OmegaConf.to_object(cfg)
    if cfg.controller is not None:
        typed.controller = controller_config(OmegaConf.to_container(cfg.controller, resolve=True))
    return typed


def report_config(cfg: DictConfig) -> ReportConfig:
    refuse_unknown_keys(cfg)
    return OmegaConf.to_object(cfg)


_APPS = {"train": train_plan, "evaluate": evaluation_plan, "stability": stability_config, "report": report_config,
         "frontier": frontier_plan}


def to_typed(app: str, cfg: DictConfig):
    """What app ``app`` (its config name) hands to the library for the composed ``cfg``."""
    return _APPS[app](cfg)
