"""``train_stage``: one curriculum stage of DDPG with TorchRL's pieces, as a recipe.

Collection runs in *rounds*: every round, each of the ``num_envs`` envs of one batched env runs
exactly one episode from a reset at the round's start. The collector yields batches of
``collect_steps`` steps of every env; after each batch the agent does ``utd * frames`` gradient
updates on the paper's batch of 64 and the exploration noise decays geometrically by the frames
collected. An env whose flow leaves the range terminates; the collector resets it, and the rest of
its round (a partial episode) is neither stored nor counted, so every counted episode starts from
the paper's reset distribution. The last round of a stage uses only as many envs as the budget has
episodes left.

Rounds make episodes the unit of everything the paper counts (budgets, the promotion window,
checkpoints), and make a checkpoint at a round boundary a complete description of the run: a
resumed run continues bit-for-bit (tested).
"""

from __future__ import annotations

import logging
import math
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from valve_torchrl.agents.ddpg import (
    FusedAdamStep,
    clip_grad_norms_,
    make_actor,
    make_critic,
    make_exploration,
    make_loss,
)
from valve_torchrl.agents.export import export_policy, exported_module
from valve_torchrl.config import GradeConfig, TrainConfig, ValveConfig
from valve_torchrl.controllers.policy import PolicyController
from valve_torchrl.envs.transforms import make_env
from valve_torchrl.io import atomic_write_json, guard_fresh
from valve_torchrl.plant.signals import Disturbances, Waveform
from valve_torchrl.simulation import make_disturbances, make_plant, simulate
from valve_torchrl.training.checkpoint import (
    CheckpointError,
    check_signature,
    load_checkpoint,
    save_checkpoint,
)
from valve_torchrl.training.loggers import MetricsWriter, close_logger, make_logger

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
    L: float  # delay, s
    f_s: float  # static friction, %
    f_d: float  # dynamic friction, %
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
    #: The fixed validation scenario with the final policy: episode, iae, settling_time_s, ...
    validation: dict[str, float] = field(default_factory=dict)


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


class _RoundTracker:
    """Follows each env's episode through the batches of a round.

    The round's episode of env ``i`` runs from the round's reset to its first ``done``; the steps
    after it (an auto-reset partial episode) and the envs beyond the round's quota are not valid.
    """

    def __init__(self, n_envs: int, loc_e: float, scale_e: float):
        self.E, self.loc_e, self.scale_e = n_envs, loc_e, scale_e

    def start(self, n_active: int) -> None:
        E = self.E
        self.active = torch.arange(E) < n_active
        self.ended = torch.zeros(E, dtype=torch.bool)
        self.ret = torch.zeros(E)
        self.steps = torch.zeros(E, dtype=torch.int64)
        self.abs_e = torch.zeros(E, dtype=torch.float64)
        self.terminated = torch.zeros(E, dtype=torch.bool)

    def add(self, batch: TensorDict) -> torch.Tensor:
        """Account for a ``(E, S)`` batch; returns its valid-step mask."""
        done = batch["next", "done"][..., 0]
        before_first = (done.cumsum(1) - done.to(torch.int64)) == 0
        valid = before_first & ~self.ended[:, None] & self.active[:, None]
        e = batch["next", "observation"][..., 1].to(torch.float64) * self.scale_e + self.loc_e
        self.abs_e += (e.abs() * valid).sum(1)
        ends = valid & done  # the step where the round's episode ends, if in this batch
        has_end = ends.any(1)
        j = ends.to(torch.int8).argmax(1)[:, None]
        self.ret = torch.where(has_end, batch["next", "episode_reward"][..., 0].gather(1, j)[:, 0], self.ret)
        self.steps = torch.where(has_end, batch["next", "step_count"][..., 0].gather(1, j)[:, 0], self.steps)
        self.terminated |= has_end & batch["next", "terminated"][..., 0].gather(1, j)[:, 0]
        self.ended |= has_end
        return valid

    def episodes(self) -> list[dict]:
        if not bool(self.ended[self.active].all()):
            raise RuntimeError("a round ended before every active env finished its episode")
        return [{"return": float(self.ret[i]), "steps": int(self.steps[i]),
                 "mean_abs_error": float(self.abs_e[i] / max(int(self.steps[i]), 1)),
                 "terminated": bool(self.terminated[i])} for i in range(self.E) if self.active[i]]


def _validation(actor, cfg: TrainConfig, stage: StageSpec, valve: ValveConfig, action_spec) -> dict[str, float]:
    """The fixed validation scenario: a step on the stage's plant, with the current actor."""
    t = cfg.train
    module = exported_module(actor, cfg.env.obs_loc, cfg.env.obs_scale, action_spec, cfg.agent.dt)
    plant = make_plant(replace(cfg.plant, L=stage.L), valve, cfg.sim.dt)
    res = simulate(plant, PolicyController(module, cfg.agent.dt), Waveform.constant(t.validation_r), Disturbances(),
                   h=cfg.sim.dt, duration=t.validation_duration, seed=0, y0=t.validation_y0, step_response=True)
    return {k: float(res.metrics[k][0]) for k in ("iae", "settling_time_s", "overshoot_pct", "valve_travel")}


def _make_update(loss, optim, target_updater, actor_params, critic_params, grad_clip: float, compile: bool,
                 cpp_wrapper: bool = True):
    """One DDPG update on a sampled batch: loss, backward, clipping, Adam, soft target update.

    ``optim`` is anything with ``step()`` and ``zero_grad(set_to_none)``: training passes
    ``FusedAdamStep`` over its ``Adam``. ``cpp_wrapper=False`` is for the benchmark's lever table.
    """

    def forward(obs, act, nobs, rew, done, term):
        td = TensorDict({"observation": obs, "action": act, ("next", "observation"): nobs,
                         ("next", "reward"): rew, ("next", "done"): done, ("next", "terminated"): term},
                        batch_size=[obs.shape[0]])
        out = loss(td)
        return out["loss_actor"] + out["loss_value"], out["loss_actor"].detach(), out["loss_value"].detach()

    # Guards only on tensors (shapes, dtypes): the loss module's Python state is fixed for the
    # whole stage, and its default guards cost as much as the compiled forward itself. The C++
    # wrapper calls the graph's kernels from C++ instead of Python: about 20 % more updates/s
    # for twice the compile time (once per process), with the same kernels and the same numbers.
    options = {"guard_filter_fn": torch.compiler.keep_tensor_guards_unsafe, "cpp_wrapper": cpp_wrapper}
    fwd = torch.compile(forward, dynamic=False, options=options) if compile else forward

    def update(*tensors: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One update on a batch given as the tensors of ``_LOSS_KEYS``, in that order."""
        total, la, lv = fwd(*tensors)
        total.backward()
        clip_grad_norms_([actor_params, critic_params], grad_clip)  # = clip_grad_norm_ per network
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
    on_start: Callable[[Any], None] | None = None,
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
    on_start : callable, optional
        Called with the ``DDPGLoss`` once its state is restored, before any collection.
    """
    out_dir = Path(out_dir)
    ckpt_path = out_dir / "checkpoint.pt"
    resumed = load_checkpoint(ckpt_path) if resume and ckpt_path.exists() else None
    if resumed is None:
        if resume:
            _discard_unsaved_start(out_dir)
        guard_fresh(out_dir, STAGE_FILES)
    warm = load_checkpoint(init_from) if init_from is not None and resumed is None else None
    out_dir.mkdir(parents=True, exist_ok=True)
    agent, expl_cfg, env_cfg = cfg.agent, cfg.exploration, cfg.env
    grade = stage.grade
    valve = ValveConfig(fS=stage.f_s, fD=stage.f_d)
    E = env_cfg.num_envs
    n_rounds = _rounds(stage.episodes, E)
    seed = cfg.seed * 1000 + stage.seed_offset

    # Seeds: network initialisation, exploration noise and replay sampling use the global RNG.
    torch.manual_seed(seed)

    # Create the env
    env = make_env(env_cfg, cfg.reward, plant_kind=cfg.plant.kind, k=cfg.plant.k, T=cfg.plant.T, L=stage.L,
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
                "done": False, "promoted": False, "reason": "", "validation": {}}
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
            if not counters.get("validation"):  # checkpoints from before the final validation
                counters["validation"] = {"episode": counters["episodes"],
                                          **_validation(actor, cfg, stage, valve, action_spec)}
            return _result(out_dir, counters)

    if on_start is not None:
        on_start(loss)

    # Create the collector: batches of collect_steps steps of every env; a round of
    # episode_steps / collect_steps batches is one episode per env, from a reset at its start.
    S = agent.collect_steps
    batches_per_round = env_cfg.episode_steps // S
    remaining = n_rounds - counters["rounds"]
    collector = Collector(
        env, policy, frames_per_batch=E * S, total_frames=max(1, remaining) * E * env_cfg.episode_steps,
        init_random_frames=max(0, agent.warmup_frames - counters["frames"]),
    )
    if resumed is not None:  # after the collector's own first reset, as in the uninterrupted run
        torch.set_rng_state(resumed["rng"]["torch"])
        env.base_env.rng.set_state(resumed["rng"]["env"])

    # Create the loggers
    writer = MetricsWriter(out_dir / "metrics.csv", METRICS_COLUMNS, keep_rows=counters["episodes"])
    logger = make_logger(cfg.logger, out_dir, f"{stage.name}_s{cfg.seed}")
    update = _make_update(loss, FusedAdamStep(optim), target_updater, actor_params, critic_params,
                          agent.grad_clip, agent.compile)

    def checkpoint() -> None:
        save_checkpoint(ckpt_path, {
            "loss": loss.state_dict(), "optim": optim.state_dict(), "exploration": noise.state_dict(),
            "replay": _dump_replay(rb), "rng": {"torch": torch.get_rng_state(), "env": env.base_env.rng.get_state()},
            "counters": counters, "signature": signature, "config": config_dict or {},
            "stage": {"name": stage.name, "grade": grade.name, "episodes": stage.episodes},
        })

    loc_e, scale_e = float(env_cfg.obs_loc[1]), float(env_cfg.obs_scale[1])
    bar = _progress(cfg.train.progress, stage.episodes, counters["episodes"], stage.name)
    t0 = time.perf_counter() - counters["wall_s"]
    last_ckpt = counters["episodes"]
    tracker = _RoundTracker(E, loc_e, scale_e)
    tracker.start(min(E, stage.episodes - counters["episodes"]))
    collector.reset()  # every round starts from a reset, the first included (see module docstring)
    la_sum = lv_sum = 0.0
    n_up_round = 0
    try:
        for i_batch, batch in enumerate(collector):
            # Store the batch's valid transitions: the round's episode of each active env
            valid = tracker.add(batch)
            stored = batch[valid].select(*_LOSS_KEYS)  # only what the loss reads
            rb.extend(stored)
            frames = stored.numel()
            counters["frames"] += frames

            # Update the agent: utd updates per collected frame
            n_up = int(round(agent.utd * frames)) if len(rb) >= agent.batch_size else 0
            for batch_tensors in _sample_blocks(rb, n_up, agent.batch_size):
                la, lv = update(*batch_tensors)
                la_sum, lv_sum = la_sum + la, lv_sum + lv
            counters["updates"] += n_up
            n_up_round += n_up
            noise.step(frames)
            collector.update_policy_weights_()
            if (i_batch + 1) % batches_per_round:
                continue

            # The round is over: log its episodes
            counters["rounds"] += 1
            wall = time.perf_counter() - t0
            la_m = float(la_sum) / n_up_round if n_up_round else math.nan
            lv_m = float(lv_sum) / n_up_round if n_up_round else math.nan
            la_sum = lv_sum = 0.0
            n_up_round = 0
            sigma_pct = expl_cfg.sigma_pct * float(noise.noise_scale)
            rows = []
            for ep in tracker.episodes():
                counters["episodes"] += 1
                counters["returns"].append(ep["return"])
                rows.append({"episode": counters["episodes"], **ep, "sigma": sigma_pct, "loss_actor": la_m,
                             "loss_value": lv_m, "wall_s": wall, "stage": stage.name, "grade": grade.name})
            writer.write(rows)
            counters["wall_s"] = wall
            mean_ret = sum(r["return"] for r in rows) / len(rows)
            ep_now = counters["episodes"]
            if logger is not None:
                for k, v in (("train/return", mean_ret), ("train/sigma_pct", sigma_pct),
                             ("train/loss_actor", la_m), ("train/loss_value", lv_m),
                             ("train/mean_abs_error", sum(r["mean_abs_error"] for r in rows) / len(rows))):
                    logger.log_scalar(k, v, step=ep_now)
            if bar is not None:
                bar.update(len(rows))
                bar.set_postfix(ret=f"{mean_ret:.0f}", sigma=f"{sigma_pct:.3f}%")

            # Validate on the fixed scenario
            every = cfg.train.validate_every
            if ep_now // every != (ep_now - len(rows)) // every:
                val = _validation(actor, cfg, stage, valve, action_spec)
                counters["validation"] = {"episode": ep_now, **val}
                if logger is not None:
                    for k, v in val.items():
                        logger.log_scalar(f"val/{k}", v, step=ep_now)
                log.info("%s episode %d: return %.1f, validation IAE %.1f, settling %.0f s", stage.name, ep_now,
                         mean_ret, val["iae"], val["settling_time_s"])

            # Promote early on a high enough running mean (optional), or stop at the budget
            reason = _promotion(counters["returns"], stage.promote_at, stage.promote_window)
            finished = ep_now >= stage.episodes or reason is not None
            if reason is not None:
                counters["promoted"], counters["reason"] = True, reason
                log.info("stage %s promoted at episode %d: %s", stage.name, ep_now, reason)
            elif finished:
                counters["reason"] = f"budget of {stage.episodes} episodes reached"
            counters["done"] = finished
            if finished and counters["validation"].get("episode") != ep_now:  # the final policy's
                counters["validation"] = {"episode": ep_now, **_validation(actor, cfg, stage, valve, action_spec)}
            if finished or ep_now - last_ckpt >= cfg.train.checkpoint_every:
                checkpoint()
                last_ckpt = ep_now
            if on_round is not None:
                on_round(dict(counters))
            if finished:
                break
            tracker.start(min(E, stage.episodes - ep_now))
            collector.reset()
    finally:
        collector.shutdown()
        if logger is not None:
            close_logger(logger)
        if bar is not None:
            bar.close()
    export_policy(actor, env_cfg.obs_loc, env_cfg.obs_scale, action_spec, agent.dt, out_dir / "policy.pt")
    atomic_write_json(out_dir / "stage.json", {"stage": stage.name, "grade": OmegaConf.to_container(
        OmegaConf.structured(grade)), **{k: v for k, v in counters.items() if k != "returns"}})
    return _result(out_dir, counters)


def _discard_unsaved_start(out_dir: Path) -> None:
    """Resuming a stage that was killed before its first checkpoint: it starts over.

    Its ``metrics.csv`` and logger folders hold only episodes that no checkpoint knows of, and
    the restarted stage rewrites them from episode 1 (the same seed, so the same episodes). A
    finished stage (``policy.pt``) is never touched; ``guard_fresh`` then refuses it.
    """
    if (out_dir / "policy.pt").exists() or (out_dir / "checkpoint.pt").exists():
        return
    stale = [p for p in (out_dir / "metrics.csv", out_dir / "logs", out_dir / "wandb") if p.exists()]
    for p in stale:
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink()
    if stale:
        log.warning("%s: killed before its first checkpoint; starting it over (removed %s)", out_dir,
                    ", ".join(p.name for p in stale))


def _result(out_dir: Path, c: dict) -> StageResult:
    return StageResult(out_dir=out_dir, episodes=c["episodes"], frames=c["frames"], updates=c["updates"],
                       wall_s=c["wall_s"], promoted=c["promoted"], reason=c["reason"], returns=list(c["returns"]),
                       validation=dict(c.get("validation") or {}))


def _sample_blocks(rb: TensorDictReplayBuffer, n_updates: int, batch_size: int):
    """The batches of ``n_updates`` updates, drawn uniformly with replacement, as tensor tuples.

    The same distribution as ``rb.sample()`` with TorchRL's ``RandomSampler``, but one index into
    the storage for all the updates of a collector batch, then views: ``rb.sample()`` costs about
    0.4 ms a call, a third of a whole update here.
    """
    if n_updates == 0:
        return
    idx = torch.randint(len(rb), (n_updates * batch_size,))
    block = rb.storage[idx]
    tensors = [block.get(k).reshape(n_updates, batch_size, *block.get(k).shape[1:]) for k in _LOSS_KEYS]
    for i in range(n_updates):
        yield tuple(t[i] for t in tensors)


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
