"""``run_training``: one stage, or a curriculum of stages chained by their checkpoints.

Layout of a run directory:

    single stage (curriculum=single):  checkpoint.pt  policy.pt  metrics.csv  stage.json
    curriculum (graded, direct, ...):  stages/NN_<grade>/{checkpoint.pt, policy.pt, metrics.csv, stage.json}
                                       policy.pt (the final stage's)  learning_curves.png
    both:                              training.json (per-stage wall times, episodes, reasons)

Stage ``n`` warm-starts from stage ``n-1``'s ``checkpoint.pt`` through the same mechanism as
``init_from``: actor, critic, targets, optimiser and exploration state carry over; the replay
buffer starts fresh unless ``curriculum.carry_replay``. With ``resume=true`` finished stages are
skipped and a half-finished one resumes from its last checkpoint, under the rules of
``training.resume`` (the same config but for the budget, logging, progress and threads; a raised
budget trains on). The top-level ``policy.pt`` is written last, atomically: it is the file that
says a run is complete (make's ``reproduce-train`` target).

Each stage trains on its own config (``TrainPlan.stage_cfgs``, made by the train app's
``entry.train_plan``): the run's, with the stage's grade, so the delay and the friction follow the
grade unless the command line set ``plant.L``, ``valve.fS`` or ``valve.fD``, which then hold in
every stage.
"""

from __future__ import annotations

import importlib
import logging
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch
from torchrl.data.replay_buffers.samplers import Sampler

from valve_torchrl.agents.builder import ACTORS, ALGORITHMS, forget_graphs_unless
from valve_torchrl.agents.ddpg import ACTOR_HEADS, EXPLORATION
from valve_torchrl.config import ConfigError, TrainConfig, validate_train
from valve_torchrl.controllers.policy_io import policy_io
from valve_torchrl.envs import COMMAND_MAPS, ENV_RESETS, ERROR_INTEGRALS, check_action_map
from valve_torchrl.envs.rewards import REWARDS
from valve_torchrl.io import (
    atomic_write_bytes,
    atomic_write_json,
    guard_fresh,
    read_json,
    same_json,
)
from valve_torchrl.training.keep import KEEP_RULES
from valve_torchrl.training.loggers import LOGGERS
from valve_torchrl.training.plan import TrainPlan
from valve_torchrl.training.resume import announce_fresh_start, check_resume_layout
from valve_torchrl.training.stage import STAGE_FILES, StageResult, StageSpec, train_stage

log = logging.getLogger(__name__)

__all__ = ["CurvesPlotter", "TrainPlan", "check_options", "finish_run", "finished_record", "new_summary", "plan_stages", "run_training",
           "stage_dir_of", "stage_summary"]

#: ``(metrics_csvs, out_png, title)``: draws a curriculum's learning curves (the train app's figure).
CurvesPlotter = Callable[[Sequence[Path], Path, str], None]


def check_options(cfg: TrainConfig) -> None:
    """Every key of a training config that names code, against its registry (``ConfigError``)."""
    for registry, value in ((REWARDS, cfg.reward.kind), (EXPLORATION, cfg.exploration.kind),
                            (LOGGERS, cfg.logger.kind), (ALGORITHMS, cfg.algo.name),
                            (ACTOR_HEADS, cfg.agent.actor.head)):
        registry.check(value)
    policy_io(cfg.obs, cfg.action, cfg.plant)  # obs=, action= and their keys (the residual's PI on this plant)
    check_reading(cfg)
    target = str(cfg.agent.sampler.get("_target_"))
    module, _, name = target.rpartition(".")
    try:  # what hydra.utils.instantiate will import (hydra's get_class would also log the failure)
        sampler = getattr(importlib.import_module(module), name) if module else None
    except (ImportError, AttributeError):
        sampler = None
    if not (isinstance(sampler, type) and issubclass(sampler, Sampler)):
        raise ConfigError(f"agent.sampler._target_ must name a torchrl.data Sampler class, got {target!r}")


def check_reading(cfg: TrainConfig) -> None:
    """The reading's switches (README "Two readings of the paper") against their registries, the
    actor head and the algorithm's actor against the action spec the command map and the valve give,
    and the ``action=`` kind against the command map (``ConfigError``)."""
    for registry, value in ((ENV_RESETS, cfg.env.reset), (COMMAND_MAPS, cfg.env.command_map),
                            (ERROR_INTEGRALS, cfg.env.error_integral), (KEEP_RULES, cfg.train.keep)):
        registry.check(value)
    spec = COMMAND_MAPS.get(cfg.env.command_map)(cfg.valve.clip).spec((1,))
    ACTOR_HEADS.get(cfg.agent.actor.head)(spec)  # a tanh head refuses an unbounded spec, naming the keys
    with torch.random.fork_rng(devices=[]):  # the algorithm's actor on that spec (SAC: tanh head, bounded
        ACTORS.get(cfg.algo.name)(spec, cfg.agent.actor, 3)  # spec), without a draw from the run's generator
    check_action_map(cfg.action.kind, cfg.env.command_map)  # action=incremental|residual_pi need the affine map


def plan_stages(plan: TrainPlan) -> list[StageSpec]:
    """The stages to train, checked before anything runs (bad budgets, unknown options, ranges)."""
    cfg = plan.cfg
    cur = cfg.curriculum
    # under a curriculum the run-level grade (grade=, nominal by default) trains no stage: its physics
    # is not checked, each stage's is, below, with the stage named
    validate_train(cfg, physics=cur.stages is None)
    check_options(cfg)
    if cur.stages is not None and cfg.train.episodes is not None:  # it would be ignored: say so
        raise ConfigError(f"train.episodes={cfg.train.episodes} sets a single stage's budget; curriculum="
                          f"{cur.name} has its stages' own (curriculum.stages[i].episodes): scale them with "
                          "curriculum.budget_scale")
    for i, stage_cfg in enumerate(plan.stage_cfgs if cur.stages is not None else ()):
        try:  # each stage's physics: the command line's keys against each grade's
            validate_train(stage_cfg)
            policy_io(stage_cfg.obs, stage_cfg.action, stage_cfg.plant)  # the residual's PI on the stage's plant
        except ConfigError as err:
            raise ConfigError(f"{err} (in curriculum stage {i + 1}, grade {stage_cfg.grade.name})") from None
    if cur.stages is None:
        episodes = cfg.train.episodes or cfg.grade.episodes
        return [StageSpec(name=cfg.grade.name, cfg=plan.stage_cfgs[0], episodes=scaled_budget(episodes, cur.budget_scale),
                          promote_window=cur.promote_window)]
    if len(plan.stage_cfgs) != len(cur.stages):
        raise ConfigError(f"curriculum.stages: {len(cur.stages)} stages but {len(plan.stage_cfgs)} stage configs")
    specs = [StageSpec(name=f"{i + 1:02d}_{stage_cfg.grade.name}", cfg=stage_cfg,
                       episodes=scaled_budget(st.episodes, cur.budget_scale), promote_at=st.promote_at,
                       promote_window=cur.promote_window, seed_offset=i)
             for i, (st, stage_cfg) in enumerate(zip(cur.stages, plan.stage_cfgs, strict=True))]
    for spec in specs:  # a rule that cannot fire is worth a word (small budgets are legitimate)
        if spec.promote_at is not None and spec.promote_window > spec.episodes:
            log.warning("curriculum stage %s: promote_at = %g can never promote: its budget of %d episodes is "
                        "below curriculum.promote_window = %d (a full window is needed)", spec.name, spec.promote_at,
                        spec.episodes, spec.promote_window)
    return specs


def scaled_budget(episodes: int, scale: float) -> int:
    """``episodes`` x ``curriculum.budget_scale``, rounded up, at least 1.

    The product is rounded to 9 decimals first: 100 x 0.07 is 7.000000000000001 in floating point,
    which ``ceil`` alone took to 8 episodes.
    """
    return max(1, math.ceil(round(episodes * scale, 9)))


def _final_return(returns: list[float], window: int) -> float:
    """Mean return of the stage's last ``window`` episodes (the promotion rule's running mean)."""
    tail = returns[-window:]
    return sum(tail) / len(tail) if tail else math.nan


def run_training(plan: TrainPlan, out_dir: str | Path, on_round=None, on_start=None,
                 plot_curves: CurvesPlotter | None = None) -> dict[str, Any]:
    """Train the planned stage or curriculum into ``out_dir``; returns the summary.

    ``on_round`` and ``on_start`` are passed to every ``train_stage`` (instrumentation, tests).
    ``plot_curves`` draws a curriculum's ``learning_curves.png`` (see :func:`finish_run`).
    """
    if plan.agents:  # training.agents builds on this module: it cannot be called from here
        raise ValueError("a plan of several agents (train.agents, train.axes) trains through "
                         "training.agents.run_agents")
    out_dir = Path(out_dir)
    typed = plan.cfg
    stages = plan_stages(plan)
    forget_graphs_unless(plan.graph_signature)  # another run's compiled graphs would be reused
    if typed.threads:  # 1 by default: the small networks lose more to thread hand-offs than they gain
        torch.set_num_threads(typed.threads)
    single = typed.curriculum.stages is None
    dirs = [stage_dir_of(out_dir, stage, single) for stage in stages]
    if not typed.resume:
        guard_fresh(out_dir, (*STAGE_FILES, "stages", "training.json"))
    else:
        check_resume_layout(out_dir, dirs, single)
        announce_fresh_start(out_dir)
    t0 = time.perf_counter()
    summary = new_summary(typed)
    prev_ckpt = Path(typed.init_from) if typed.init_from else None
    for i, (stage, stage_dir) in enumerate(zip(stages, dirs, strict=True)):
        res = train_stage(
            stage, stage_dir, init_from=prev_ckpt, carry_replay=typed.curriculum.carry_replay and i > 0,
            resume=typed.resume, on_round=on_round, on_start=on_start, config_dict=plan.resolved,
            may_extend=not any(_started(d) for d in dirs[i + 1:]),
        )
        summary["stages"].append(stage_summary(stage, res))
        prev_ckpt = stage_dir / "checkpoint.pt"
    return finish_run(out_dir, typed, stages, summary, t0, plot_curves)


def new_summary(typed: TrainConfig) -> dict[str, Any]:
    """The start of ``training.json``: the run's curriculum, seed and threads, no stages yet."""
    return {"curriculum": typed.curriculum.name, "seed": typed.seed, "threads": typed.threads, "stages": []}


def stage_dir_of(out_dir: Path, stage: StageSpec, single: bool) -> Path:
    """Where a stage writes: the run directory for one stage, ``stages/NN_<grade>/`` in a curriculum."""
    return out_dir if single else out_dir / "stages" / stage.name


def stage_summary(stage: StageSpec, res: StageResult) -> dict[str, Any]:
    """A stage's entry of ``training.json``."""
    return {"stage": stage.name, "grade": stage.grade.name, "L": stage.L, "fS": stage.f_s, "fD": stage.f_d,
            "episodes": res.episodes, "budget": stage.episodes, "frames": res.frames, "updates": res.updates,
            "wall_s": res.wall_s, "promoted": res.promoted, "reason": res.reason,
            "final_return": _final_return(res.returns, stage.promote_window), "validation": res.validation,
            **({"kept_episode": res.kept_episode} if stage.cfg.train.keep != "last" else {})}


def finish_run(out_dir: Path, typed: TrainConfig, stages: list[StageSpec], summary: dict[str, Any],
               t0: float, plot_curves: CurvesPlotter | None = None) -> dict[str, Any]:
    """A curriculum's learning curves, then ``training.json``, then its final ``policy.pt``; the summary.

    ``plot_curves(metrics_csvs, out_png, title)`` draws the learning curves (the train app passes
    ``reporting.figures.plot_learning_curves``: figures belong to the layers above training); None
    draws none. It runs before ``training.json`` is written, so a run killed while drawing resumes
    and draws them.

    A finished run resumed again (``finished_record``) returns its record as written (its numbers as
    JSON holds them: a NaN as None), draws nothing and rewrites nothing but a missing ``policy.pt``.
    ``wall_s`` is the wall time of the processes that finished the run: this one's, plus the
    earlier record's when a raised budget trained a finished run on. A process killed before the end
    adds nothing; ``stage_wall_s``, the stages' own clocks kept in their checkpoints, counts them all.
    """
    single = typed.curriculum.stages is None
    previous = finished_record(out_dir, summary) if typed.resume else None
    if previous is not None:  # a finished run resumed again: it trained nothing, its record stays
        if not single:
            _publish_policy(out_dir / "stages" / stages[-1].name / "policy.pt", out_dir / "policy.pt")
        return previous
    if not single and plot_curves is not None:
        plot_curves([out_dir / "stages" / s.name / "metrics.csv" for s in stages],
                             out_dir / "learning_curves.png", f"{typed.curriculum.name}, seed {typed.seed}")
    last = summary["stages"][-1]
    # The objective of a hyperparameter search (lower is better): the final policy's IAE on the
    # fixed validation step of the last stage's plant
    summary["objective"] = {"name": "validation_iae", "value": last["validation"]["iae"]}
    summary["final_return"] = last["final_return"]
    earlier = (_read_record(out_dir) or {}).get("wall_s", 0.0) if typed.resume else 0.0
    summary["wall_s"] = earlier + time.perf_counter() - t0
    summary["stage_wall_s"] = sum(s["wall_s"] for s in summary["stages"])
    atomic_write_json(out_dir / "training.json", summary)
    if not single:
        _publish_policy(out_dir / "stages" / stages[-1].name / "policy.pt", out_dir / "policy.pt")
    return summary


def _read_record(out_dir: Path) -> dict[str, Any] | None:
    """``out_dir``'s ``training.json``, or None when it has none (yet) or it cannot be read (then it
    is rewritten: not a reason to lose the training just done)."""
    return read_json(Path(out_dir) / "training.json")


def finished_record(out_dir: Path, summary: dict[str, Any]) -> dict[str, Any] | None:
    """The ``training.json`` of a finished run that this resume trained nothing more of, else None.

    A resume of a finished run goes through every stage and finds each finished: its stage entries
    are the record's, as JSON writes them (a float reads back as written, a NaN as null). Its record
    then stays as written: its ``wall_s`` is the time that trained it, not this call's few seconds
    (which once overwrote it, and the studies' "training s" with it).
    """
    record = _read_record(out_dir)
    if record is None or "objective" not in record:
        return None
    return record if same_json(record["stages"], summary["stages"]) else None


def _publish_policy(final: Path, top: Path) -> None:
    """The curriculum's ``policy.pt``: written last, and whole or not at all (make's reproduce-train
    target is this file). Left as it is when it holds the same policy, so a resume of a finished run
    does not make it look newer than the evaluations and fronts made from it (``apps.run_evaluation_job``
    and make's reproduce-frontier refuse those)."""
    data = final.read_bytes()
    if not (top.is_file() and top.read_bytes() == data):
        atomic_write_bytes(top, data)


def _started(stage_dir: Path) -> bool:
    """Whether a stage has begun training (a checkpoint, or episodes logged)."""
    return (stage_dir / "checkpoint.pt").exists() or (stage_dir / "metrics.csv").exists()
