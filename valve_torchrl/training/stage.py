"""``train_stage``: one curriculum stage of DDPG with TorchRL's pieces, as a recipe.

Collection runs in *rounds*: every round, each of the ``num_envs`` envs runs exactly one episode
from a fresh reset (the collector's ``reset_at_each_iter``). An env whose flow leaves the range
terminates; its remaining steps in the round are discarded, not stored. Rounds make episodes the
unit of everything the paper counts (budgets, the promotion window, checkpoints), and make a
checkpoint at a round boundary a complete description of the run: a resumed run continues
bit-for-bit (tested).

After each round the agent does ``utd * frames`` gradient updates on the paper's batch of 64,
then the exploration noise decays geometrically by the frames collected.
"""

from __future__ import annotations

import csv
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from valve_torchrl.agents.ddpg import make_actor, make_critic, make_exploration, make_loss
from valve_torchrl.agents.export import export_policy, exported_module
from valve_torchrl.config import GradeConfig, TrainConfig, ValveConfig
from valve_torchrl.controllers.policy import PolicyController
from valve_torchrl.envs.transforms import make_env
from valve_torchrl.io import atomic_write_json, guard_fresh
from valve_torchrl.plant.signals import Disturbances, Waveform
from valve_torchrl.simulation import make_disturbances, make_plant, simulate
from valve_torchrl.training.checkpoint import CheckpointError, check_signature, load_checkpoint, save_checkpoint
from valve_torchrl.training.loggers import MetricsWriter, make_logger

log = logging.getLogger(__name__)

__all__ = ["METRICS_COLUMNS", "StageSpec", "train_stage"]

METRICS_COLUMNS = (
    "episode", "return", "steps", "mean_abs_error", "sigma", "loss_actor", "loss_value", "wall_s",
    "terminated", "stage", "grade",
)
STAGE_FILES = ("checkpoint.pt", "policy.pt", "metrics.csv")
_LOSS_KEYS = ("observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"),
              ("next", "terminated"))


@dataclass
class StageSpec:
    """One stage: a grade trained for a number of episodes (rounded up to whole rounds)."""

    name: str  # e.g. "01_I_1"
    grade: GradeConfig
    episodes: int
    promote_at: float | None = None
    promote_window: int = 50
    seed_offset: int = 0


@dataclass
class StageResult:
    out_dir: Path
    episodes: int
    frames: int
    updates: int
    wall_s: float
    promoted: bool
    reason: str
    returns: list[float] = field(repr=False, default_factory=list)


def network_signature(cfg: TrainConfig, action_spec) -> dict[str, Any]:
    """What a checkpoint must match to be loaded into this run."""
    return {
        "observation_shape": [3],
        "action_shape": list(action_spec.shape),
        "action_low": float(action_spec.space.low.min()),
        "action_high": float(action_spec.space.high.max()),
        "actor_hidden": list(cfg.agent.actor.hidden),
        "actor_activation": cfg.agent.actor.activation,
        "critic_state_cells": list(cfg.agent.critic.state_cells),
        "critic_action_cells": int(cfg.agent.critic.action_cells),
        "obs_loc": [float(v) for v in cfg.env.obs_loc],
        "obs_scale": [float(v) for v in cfg.env.obs_scale],
        "exploration_kind": cfg.exploration.kind,
    }


def _rounds(episodes: int, num_envs: int) -> int:
    return max(1, math.ceil(episodes / num_envs))


def _episode_stats(batch: TensorDict, loc_e: float, scale_e: float) -> dict[str, torch.Tensor]:
    """Per-env episode of a round: valid-step mask, return, length, mean |e|, terminated."""
    done = batch["next", "done"][..., 0]  # (E, T)
    first = (done.cumsum(1) - done.to(torch.int64)) == 0  # steps up to and including the first done
    steps = first.sum(1)
    last = (steps - 1).clamp(min=0)
    e = batch["next", "observation"][..., 1] * scale_e + loc_e
    mean_abs_e = (e.abs() * first).sum(1) / steps.clamp(min=1)
    ret = batch["next", "episode_reward"][..., 0].gather(1, last[:, None])[:, 0]
    terminated = batch["next", "terminated"][..., 0].gather(1, last[:, None])[:, 0]
    return {"valid": first, "return": ret, "steps": steps, "mean_abs_error": mean_abs_e, "terminated": terminated}


def _validation(actor, cfg: TrainConfig, grade: GradeConfig, valve: ValveConfig, action_spec) -> dict[str, float]:
    """The fixed validation scenario: a step on the stage's plant, with the current actor."""
    t = cfg.train
    module = exported_module(actor, cfg.env.obs_loc, cfg.env.obs_scale, action_spec, cfg.agent.dt)
    plant = make_plant(cfg.plant, valve, cfg.sim.dt)
    res = simulate(plant, PolicyController(module, cfg.agent.dt), Waveform.constant(t.validation_r), Disturbances(),
                   h=cfg.sim.dt, duration=t.validation_duration, seed=0, y0=t.validation_y0, step_response=True)
    return {k: float(res.metrics[k][0]) for k in ("iae", "settling_time_s", "overshoot_pct", "valve_travel")}


def _make_update(loss, optim, target_updater, actor_params, critic_params, grad_clip: float, compile: bool):
    """One DDPG update on a sampled batch: loss, backward, clipping, Adam, soft target update."""

    def forward(obs, act, nobs, rew, done, term):
        td = TensorDict({"observation": obs, "action": act, ("next", "observation"): nobs,
                         ("next", "reward"): rew, ("next", "done"): done, ("next", "terminated"): term},
                        batch_size=[obs.shape[0]])
        out = loss(td)
        return out["loss_actor"] + out["loss_value"], out["loss_actor"].detach(), out["loss_value"].detach()

    fwd = torch.compile(forward, dynamic=False) if compile else forward

    def update(sample: TensorDict) -> tuple[torch.Tensor, torch.Tensor]:
        total, la, lv = fwd(*(sample.get(k) for k in _LOSS_KEYS))
        total.backward()
        torch.nn.utils.clip_grad_norm_(actor_params, grad_clip, foreach=True)
        torch.nn.utils.clip_grad_norm_(critic_params, grad_clip, foreach=True)
        optim.step()
        optim.zero_grad(set_to_none=True)
        target_updater.step()
        return la, lv

    return update


def train_stage(
    cfg: TrainConfig,
    stage: StageSpec,
    out_dir: str | Path,
    *,
    init_from: str | Path | None = None,
    carry_replay: bool = False,
    resume: bool = False,
    on_round: Callable[[dict[str, Any]], None] | None = None,
    config_dict: dict | None = None,
) -> StageResult:
    """Train one stage into ``out_dir`` (``checkpoint.pt``, ``policy.pt``, ``metrics.csv``).

    Parameters
    ----------
    cfg : TrainConfig
        The resolved run config (its ``grade``/``valve`` are ignored: ``stage.grade`` is used).
    stage : StageSpec
        The grade and budget.
    init_from : path, optional
        Warm start from another stage's checkpoint: networks, targets, optimiser and exploration
        state (and the replay buffer with ``carry_replay``).
    resume : bool
        Continue from ``out_dir/checkpoint.pt`` (a killed run); a finished stage returns at once.
    on_round : callable, optional
        Called after each round with the counters (tests interrupt runs through it).
    """
    out_dir = Path(out_dir)
    ckpt_path = out_dir / "checkpoint.pt"
    resumed = load_checkpoint(ckpt_path) if resume and ckpt_path.exists() else None
    if resumed is None:
        guard_fresh(out_dir, STAGE_FILES)
    warm = load_checkpoint(init_from) if init_from is not None and resumed is None else None
    out_dir.mkdir(parents=True, exist_ok=True)
    agent, expl_cfg, env_cfg = cfg.agent, cfg.exploration, cfg.env
    grade = stage.grade
    valve = ValveConfig(fS=8.4 * grade.friction, fD=3.524 * grade.friction)
    E = env_cfg.num_envs
    n_rounds = _rounds(stage.episodes, E)
    seed = cfg.seed * 1000 + stage.seed_offset

    # Seeds: network initialisation, exploration noise and replay sampling use the global RNG.
    torch.manual_seed(seed)

    # Create the env
    env = make_env(env_cfg, cfg.reward, plant_kind=cfg.plant.kind, k=cfg.plant.k, T=cfg.plant.T, L=grade.L,
                   f_s=valve.fS, f_d=valve.fD, sim_dt=cfg.sim.dt, agent_dt=agent.dt,
                   disturbances=make_disturbances(cfg.noise), seed=seed)
    action_spec = env.action_spec_unbatched

    # Create the actor, critic, loss and exploration
    actor = make_actor(action_spec, agent.actor.hidden, agent.actor.activation)
    critic = make_critic(agent.critic.state_cells, agent.critic.action_cells)
    loss, target_updater = make_loss(actor, critic, agent.gamma, agent.tau)
    policy, noise = make_exploration(actor, action_spec, expl_cfg.kind, expl_cfg.sigma_pct, expl_cfg.decay,
                                     theta=expl_cfg.theta, dt=agent.dt)

    # Create the optimiser: one fused Adam, a group per network (the paper's two learning rates)
    actor_params = list(loss.actor_network_params.values(True, True))
    critic_params = list(loss.value_network_params.values(True, True))
    optim = torch.optim.Adam([{"params": actor_params, "lr": agent.lr_actor},
                              {"params": critic_params, "lr": agent.lr_critic}], fused=True)

    # Create the replay buffer
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(agent.buffer_size), batch_size=agent.batch_size)

    # Restore state: a warm start from another stage, or this stage's own checkpoint
    signature = network_signature(cfg, action_spec)
    counters = {"episodes": 0, "frames": 0, "updates": 0, "rounds": 0, "wall_s": 0.0, "returns": [],
                "done": False, "promoted": False, "reason": ""}
    source = resumed or warm
    if source is not None:
        check_signature(source["signature"], signature, ckpt_path if resumed else init_from)
        loss.load_state_dict(source["loss"])
        optim.load_state_dict(source["optim"])
        noise.load_state_dict(source["exploration"])
        if resumed is not None or carry_replay:
            _load_replay(rb, source["replay"])
    if resumed is not None:
        counters.update(resumed["counters"])
        if counters["done"]:
            log.info("stage %s already finished (%s)", stage.name, counters["reason"])
            return _result(out_dir, counters)

    # Create the collector: one episode per env per round (an env that terminates early is reset by
    # the collector; the rest of its round is not stored)
    frames_per_round = E * env_cfg.episode_steps
    remaining = n_rounds - counters["rounds"]
    collector = Collector(
        env, policy, frames_per_batch=frames_per_round, total_frames=max(1, remaining) * frames_per_round,
        init_random_frames=max(0, agent.warmup_frames - counters["frames"]), reset_at_each_iter=True,
    )
    if resumed is not None:  # after the collector's own first reset, as in the uninterrupted run
        torch.set_rng_state(resumed["rng"]["torch"])
        env.base_env.rng.set_state(resumed["rng"]["env"])

    # Create the loggers
    writer = MetricsWriter(out_dir / "metrics.csv", METRICS_COLUMNS, keep_rows=counters["episodes"])
    logger = make_logger(cfg.logger, out_dir, f"{stage.name}_s{cfg.seed}")
    update = _make_update(loss, optim, target_updater, actor_params, critic_params, agent.grad_clip, agent.compile)

    def checkpoint() -> None:
        save_checkpoint(ckpt_path, {
            "loss": loss.state_dict(), "optim": optim.state_dict(), "exploration": noise.state_dict(),
            "replay": _dump_replay(rb), "rng": {"torch": torch.get_rng_state(), "env": env.base_env.rng.get_state()},
            "counters": counters, "signature": signature, "config": config_dict or {},
            "stage": {"name": stage.name, "grade": grade.name, "episodes": stage.episodes},
        })

    loc_e, scale_e = float(env_cfg.obs_loc[1]), float(env_cfg.obs_scale[1])
    bar = _progress(cfg.train.progress, n_rounds * E, counters["episodes"], stage.name)
    t0 = time.perf_counter() - counters["wall_s"]
    last_ckpt = counters["episodes"]
    try:
        for batch in collector:
            # Store the round's valid transitions
            stats = _episode_stats(batch, loc_e, scale_e)
            valid = batch[stats["valid"]]
            rb.extend(valid)
            frames = valid.numel()
            counters["frames"] += frames

            # Update the agent: utd updates per collected frame
            la_sum = lv_sum = 0.0
            n_up = int(round(agent.utd * frames)) if len(rb) >= agent.batch_size else 0
            for _ in range(n_up):
                idx = torch.randint(len(rb), (agent.batch_size,))
                la, lv = update(rb.storage[idx])  # direct storage index: 6x faster than rb.sample()
                la_sum, lv_sum = la_sum + la, lv_sum + lv
            counters["updates"] += n_up
            la_m = float(la_sum) / n_up if n_up else math.nan
            lv_m = float(lv_sum) / n_up if n_up else math.nan
            sigma_pct = expl_cfg.sigma_pct * float(noise.noise_scale)
            noise.step(frames)
            collector.update_policy_weights_()

            # Log the round's episodes
            counters["rounds"] += 1
            wall = time.perf_counter() - t0
            rows = []
            for i in range(E):
                counters["episodes"] += 1
                ret = float(stats["return"][i])
                counters["returns"].append(ret)
                rows.append({"episode": counters["episodes"], "return": ret, "steps": int(stats["steps"][i]),
                             "mean_abs_error": float(stats["mean_abs_error"][i]), "sigma": sigma_pct,
                             "loss_actor": la_m, "loss_value": lv_m, "wall_s": wall,
                             "terminated": bool(stats["terminated"][i]), "stage": stage.name, "grade": grade.name})
            writer.write(rows)
            counters["wall_s"] = wall
            mean_ret = sum(r["return"] for r in rows) / E
            if logger is not None:
                step = counters["episodes"]
                for k, v in (("train/return", mean_ret), ("train/sigma_pct", sigma_pct),
                             ("train/loss_actor", la_m), ("train/loss_value", lv_m),
                             ("train/mean_abs_error", float(stats["mean_abs_error"].mean()))):
                    logger.log_scalar(k, v, step=step)
            if bar is not None:
                bar.update(E)
                bar.set_postfix(ret=f"{mean_ret:.0f}", sigma=f"{sigma_pct:.3f}%")

            # Validate on the fixed scenario
            ep = counters["episodes"]
            if ep // cfg.train.validate_every != (ep - E) // cfg.train.validate_every:
                val = _validation(actor, cfg, grade, valve, action_spec)
                if logger is not None:
                    for k, v in val.items():
                        logger.log_scalar(f"val/{k}", v, step=ep)
                log.info("%s episode %d: return %.1f, validation IAE %.1f, settling %.0f s", stage.name, ep,
                         mean_ret, val["iae"], val["settling_time_s"])

            # Promote early on a high enough running mean (optional)
            reason = _promotion(counters["returns"], stage.promote_at, stage.promote_window)
            finished = counters["rounds"] >= n_rounds or reason is not None
            if reason is not None:
                counters["promoted"], counters["reason"] = True, reason
                log.info("stage %s promoted at episode %d: %s", stage.name, ep, reason)
            elif finished:
                counters["reason"] = f"budget of {n_rounds * E} episodes reached"
            counters["done"] = finished
            if finished or ep - last_ckpt >= cfg.train.checkpoint_every:
                checkpoint()
                last_ckpt = ep
            if on_round is not None:
                on_round(dict(counters))
            if finished:
                break
    finally:
        collector.shutdown()
        if bar is not None:
            bar.close()
    export_policy(actor, env_cfg.obs_loc, env_cfg.obs_scale, action_spec, agent.dt, out_dir / "policy.pt")
    atomic_write_json(out_dir / "stage.json", {"stage": stage.name, "grade": OmegaConf.to_container(
        OmegaConf.structured(grade)), **{k: v for k, v in counters.items() if k != "returns"}})
    return _result(out_dir, counters)


def _result(out_dir: Path, c: dict) -> StageResult:
    return StageResult(out_dir=out_dir, episodes=c["episodes"], frames=c["frames"], updates=c["updates"],
                       wall_s=c["wall_s"], promoted=c["promoted"], reason=c["reason"], returns=list(c["returns"]))


def _promotion(returns: list[float], threshold: float | None, window: int) -> str | None:
    """The promotion rule: the mean return over the last ``window`` episodes reaches ``threshold``."""
    if threshold is None or len(returns) < window:
        return None
    mean = sum(returns[-window:]) / window
    if mean >= threshold:
        return f"mean return {mean:.1f} over the last {window} episodes reached promote_at = {threshold:g}"
    return None


def _dump_replay(rb: TensorDictReplayBuffer) -> dict:
    n = len(rb)
    if n == 0:
        return {"size": 0}
    return {"size": n, "data": rb.storage[torch.arange(n)].to_dict()}


def _load_replay(rb: TensorDictReplayBuffer, dumped: dict) -> None:
    if dumped.get("size", 0) == 0:
        return
    data = TensorDict.from_dict(dumped["data"], batch_size=[dumped["size"]])
    if data.batch_size != torch.Size([dumped["size"]]):
        raise CheckpointError("checkpoint: the stored replay buffer is inconsistent")
    rb.extend(data)


def _progress(enabled: bool, total: int, initial: int, name: str):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc=name, unit="ep", dynamic_ncols=True)
