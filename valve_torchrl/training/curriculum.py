"""``run_training``: one stage, or a curriculum of stages chained by their checkpoints.

Layout of a run directory:

    single stage (curriculum=single):  checkpoint.pt  policy.pt  metrics.csv  stage.json
    curriculum (graded, direct, ...):  stages/NN_<grade>/{checkpoint.pt, policy.pt, metrics.csv, stage.json}
                                       policy.pt (the final stage's)  learning_curves.png
    both:                              training.json (per-stage wall times, episodes, reasons)

Stage ``n`` warm-starts from stage ``n-1``'s ``checkpoint.pt`` through the same mechanism as
``init_from``: actor, critic, targets, optimiser and exploration state carry over; the replay
buffer starts fresh unless ``curriculum.carry_replay``. With ``resume=true`` finished stages are
skipped and a half-finished one resumes from its last checkpoint.
"""

from __future__ import annotations

import logging
import math
import shutil
import time
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from valve_torchrl.config import (
    ConfigError,
    GradeConfig,
    TrainConfig,
    grade_option,
    validate_train,
)
from valve_torchrl.io import atomic_write_json, guard_fresh
from valve_torchrl.training.stage import STAGE_FILES, StageSpec, train_stage

log = logging.getLogger(__name__)

__all__ = ["plan_stages", "run_training"]

NOMINAL_FS, NOMINAL_FD = 8.4, 3.524


def plan_stages(cfg: TrainConfig) -> list[StageSpec]:
    """The stages to train, checked before anything runs (unknown grade, empty list, bad budget)."""
    cur = cfg.curriculum
    if cur.stages is None:
        episodes = cfg.train.episodes or cfg.grade.episodes
        episodes = max(1, math.ceil(episodes * cur.budget_scale))
        return [StageSpec(name=cfg.grade.name, grade=cfg.grade, episodes=episodes, L=cfg.plant.L,
                          f_s=cfg.valve.fS, f_d=cfg.valve.fD, promote_window=cur.promote_window)]
    if len(cur.stages) == 0:
        raise ConfigError("curriculum.stages must hold at least one stage, got an empty list")
    specs = []
    for i, st in enumerate(cur.stages):
        if st.episodes < 1:
            raise ConfigError(f"curriculum.stages[{i}].episodes must be >= 1, got {st.episodes}")
        grade: GradeConfig = grade_option(st.grade)
        specs.append(StageSpec(
            name=f"{i + 1:02d}_{grade.name}", grade=grade,
            episodes=max(1, math.ceil(st.episodes * cur.budget_scale)),
            L=grade.L, f_s=NOMINAL_FS * grade.friction, f_d=NOMINAL_FD * grade.friction,
            promote_at=st.promote_at, promote_window=cur.promote_window, seed_offset=i,
        ))
    return specs


def _final_return(returns: list[float], window: int) -> float:
    """Mean return of the stage's last ``window`` episodes (the promotion rule's running mean)."""
    tail = returns[-window:]
    return sum(tail) / len(tail) if tail else math.nan


def run_training(cfg: DictConfig, out_dir: str | Path, on_round=None, on_start=None) -> dict[str, Any]:
    """Train the configured stage or curriculum into ``out_dir``; returns the summary.

    ``on_round`` and ``on_start`` are passed to every ``train_stage`` (instrumentation, tests).
    """
    out_dir = Path(out_dir)
    typed: TrainConfig = OmegaConf.to_object(cfg)
    validate_train(typed)
    stages = plan_stages(typed)
    if typed.threads:  # 1 by default: the small networks lose more to thread hand-offs than they gain
        torch.set_num_threads(typed.threads)
    single = typed.curriculum.stages is None
    if not typed.resume:
        guard_fresh(out_dir, (*STAGE_FILES, "stages", "training.json"))
    config_dict = OmegaConf.to_container(cfg, resolve=True)
    t0 = time.perf_counter()
    summary: dict[str, Any] = {"curriculum": typed.curriculum.name, "seed": typed.seed, "threads": typed.threads,
                               "stages": []}
    prev_ckpt = Path(typed.init_from) if typed.init_from else None
    for i, stage in enumerate(stages):
        stage_dir = out_dir if single else out_dir / "stages" / stage.name
        res = train_stage(
            typed, stage, stage_dir, init_from=prev_ckpt,
            carry_replay=typed.curriculum.carry_replay and i > 0,
            resume=typed.resume, on_round=on_round, on_start=on_start, config_dict=config_dict,
        )
        summary["stages"].append({"stage": stage.name, "grade": stage.grade.name, "L": stage.L, "fS": stage.f_s,
                                  "fD": stage.f_d, "episodes": res.episodes, "budget": stage.episodes,
                                  "frames": res.frames, "updates": res.updates, "wall_s": res.wall_s,
                                  "promoted": res.promoted, "reason": res.reason,
                                  "final_return": _final_return(res.returns, stage.promote_window),
                                  "validation": res.validation})
        prev_ckpt = stage_dir / "checkpoint.pt"
    if not single:
        shutil.copyfile(prev_ckpt.parent / "policy.pt", out_dir / "policy.pt")
        from valve_torchrl.reporting.figures import plot_learning_curves

        plot_learning_curves([out_dir / "stages" / s.name / "metrics.csv" for s in stages],
                             out_dir / "learning_curves.png", title=f"{typed.curriculum.name}, seed {typed.seed}")
    last = summary["stages"][-1]
    # The objective of a hyperparameter search (lower is better): the final policy's IAE on the
    # fixed validation step of the last stage's plant
    summary["objective"] = {"name": "validation_iae", "value": last["validation"]["iae"]}
    summary["final_return"] = last["final_return"]
    summary["wall_s"] = time.perf_counter() - t0
    summary["stage_wall_s"] = sum(s["wall_s"] for s in summary["stages"])
    atomic_write_json(out_dir / "training.json", summary)
    return summary
