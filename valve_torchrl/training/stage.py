"""``train_stage``: one curriculum stage with TorchRL's pieces, as a recipe.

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

``train_stage`` reads top to bottom as the recipe (TorchRL's ``sota-implementations/ddpg``
shape); the factories and the steps of a round follow it.
"""

from __future__ import annotations

import contextlib
import logging
import math
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import Unbounded

from valve_torchrl.agents.builder import Agent, make_agent, make_update
from valve_torchrl.agents.export import export_face, exported_module
from valve_torchrl.agents.fast_path import fast_path_enabled
from valve_torchrl.checkpoint import check_signature, load_checkpoint, save_checkpoint
from valve_torchrl.config import GradeConfig, TrainConfig
from valve_torchrl.controllers.policy import policy_controller
from valve_torchrl.controllers.policy_io import LEGACY_SIGNATURE, PolicyIO, policy_io
from valve_torchrl.envs.transforms import make_env, observation_affine
from valve_torchrl.io import atomic_write_json, guard_fresh
from valve_torchrl.plant.signals import Disturbances, Waveform
from valve_torchrl.simulation import make_disturbances, make_plant, resolve_device, simulate
from valve_torchrl.training.dual import TravelDual, make_travel_dual
from valve_torchrl.training.keep import KeptAgent
from valve_torchrl.training.loggers import MetricsWriter, close_logger, make_logger
from valve_torchrl.training.replay import (
    dump_replay,
    load_replay,
    make_replay_buffer,
    replay_updates,
    update_options,
)
from valve_torchrl.training.resume import (
    apply_learning_rates,
    check_resume,
    continue_to_budget,
    learning_rates,
    lr_keys,
    trim_scalar_logs,
)
from valve_torchrl.training.state import TrainingState

log = logging.getLogger(__name__)

__all__ = ["METRICS_COLUMNS", "STAGE_FILES", "StageResult", "StageSpec", "metrics_columns", "train_stage"]

STAGE_FILES = ("checkpoint.pt", "policy.pt", "metrics.csv")
#: Signature keys added after the first checkpoints were written, with the value those implied.
SIGNATURE_DEFAULTS = {"algo": "ddpg", "actor_head": "tanh", "command_map": "affine", "obs_norm": True,
                      "error_integral": "continuous", **LEGACY_SIGNATURE}


#: ``metrics.csv``'s columns under a travel budget (``training.dual``): the multiplier the round's
#: episodes were priced at, and the round's mean valve travel per agent step (%) it was updated from.
DUAL_COLUMNS = ("travel_weight", "travel_per_step")


def metrics_columns(loss_names: tuple[str, ...], travel_budget: bool = False) -> tuple[str, ...]:
    """``metrics.csv``'s columns for an agent whose losses are ``loss_names`` (and with a travel
    budget, ``DUAL_COLUMNS`` last: without one, today's files byte for byte)."""
    return ("episode", "return", "steps", "mean_abs_error", "sigma", *loss_names, "wall_s", "terminated",
            "stage", "grade", *(DUAL_COLUMNS if travel_budget else ()))


METRICS_COLUMNS = metrics_columns(("loss_actor", "loss_value"))  # DDPG's


@dataclass
class StageSpec:
    """One stage: its config (the run's, with the stage's grade), and its budget.

    ``cfg.plant`` and ``cfg.valve`` are the stage's physics: the grade's delay and friction unless
    the command line set ``plant.L``, ``valve.fS`` or ``valve.fD`` (``entry.train_plan``).
    """

    name: str  # e.g. "01_I_1"
    cfg: TrainConfig
    episodes: int  # the budget; the last round runs only as many envs as it has episodes left
    promote_at: float | None = None
    promote_window: int = 50
    seed_offset: int = 0

    @property
    def grade(self) -> GradeConfig:
        return self.cfg.grade

    @property
    def L(self) -> float:
        """Delay, s."""
        return self.cfg.plant.L

    @property
    def f_s(self) -> float:
        """Static friction, % of travel."""
        return self.cfg.valve.fS

    @property
    def f_d(self) -> float:
        """Dynamic friction, % of travel."""
        return self.cfg.valve.fD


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
    kept_episode: int | None = None  # train.keep=first_above: the episode of the kept agent (training.keep)
    #: The fixed validation scenario with the final policy: episode, iae, settling_time_s, ...
    validation: dict[str, float] = field(default_factory=dict)


def train_stage(
    stage: StageSpec,
    out_dir: str | Path,
    *,
    init_from: str | Path | None = None,
    carry_replay: bool = False,
    resume: bool = False,
    on_round: Callable[[dict[str, Any]], None] | None = None,
    on_start: Callable[[Any], None] | None = None,
    config_dict: dict | None = None,
    may_extend: bool = True,
) -> StageResult:
    """Train one stage into ``out_dir`` (``checkpoint.pt``, ``policy.pt``, ``metrics.csv``).

    Parameters
    ----------
    stage : StageSpec
        The stage's config (plant, valve and grade included) and budget.
    init_from : path, optional
        Warm start from another stage's checkpoint: networks, targets, optimiser and exploration
        state (and the replay buffer with ``carry_replay``).
    resume : bool
        Continue from ``out_dir/checkpoint.pt`` (a killed run), after the checks of
        ``training.resume.check_resume``; a finished stage returns at once (exporting what a kill
        left unexported), unless its budget was raised and ``may_extend``.
    on_round : callable, optional
        Called after each round with the counters (tests interrupt runs through it).
    on_start : callable, optional
        Called with the loss module once its state is restored, before any collection.
    config_dict : dict, optional
        The run's resolved config, stored in every checkpoint (and checked on resume).
    may_extend : bool
        A finished stage may train on to a raised budget (false: a later stage started from it).
    """
    cfg, out_dir = stage.cfg, Path(out_dir)
    resumed, warm = _checkpoints_to_restore(out_dir, resume, init_from, resumed_checkpoint(out_dir, resume))
    if resumed is not None:  # the same config, and its history on disk (nothing is written before)
        check_resume(resumed, out_dir / "checkpoint.pt", config_dict)
    out_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed := cfg.seed * 1000 + stage.seed_offset)  # networks, noise and replay draws

    # Create the env, the agent and the replay buffer
    env = make_stage_env(cfg, seed)
    action_spec, io = env.action_spec_unbatched, env.base_env.io
    agent = make_agent(cfg.agent, cfg.exploration, action_spec, fast_path=fast_path_enabled(cfg.agent.fast_path),
                       algo=cfg.algo, obs_dim=io.width)
    rb = make_replay_buffer(cfg.agent.buffer_size, cfg.agent.sampler)
    state = TrainingState()
    keep = make_keep_rule(cfg)
    dual = make_travel_dual(cfg.reward)  # None without reward.travel_budget

    # Restore: this stage's own checkpoint (resume), or a warm start from another stage's
    signature = {**network_signature(cfg, action_spec), **agent.signature}
    configured_lrs = learning_rates(agent.optim)
    _restore(resumed or warm, signature, agent, rb, state, resumed=resumed is not None, carry_replay=carry_replay,
             where=out_dir / "checkpoint.pt" if resumed else init_from, dual=dual)
    if warm is not None:  # a warm start trains with this run's learning rates, not the source's
        apply_learning_rates(agent.optim, configured_lrs, init_from, lr_keys(cfg.agent, configured_lrs))
    if resumed is not None:  # a raised budget reopens a finished stage; a lowered one is refused
        continue_to_budget(state, stage.episodes, f"stage {stage.name} ({out_dir})", may_extend=may_extend)
        keep.load_state_dict(resumed.get("kept"))
    face = export_face(signature, io, (cfg.valve.clip, cfg.valve.boundary))  # what policy.pt declares: head, command map, bounds, normalisation, obs=/action=
    if state.done:
        return _already_finished(stage, state, agent, action_spec, out_dir, keep, face)
    if on_start is not None:
        on_start(agent.loss)

    # Create the collector, the loggers and the update
    collector = make_collector(env, agent.policy, cfg.agent.collect_steps, cfg.env.episode_steps,
                               rounds_left=_rounds(stage.episodes - state.episodes, cfg.env.num_envs),
                               # the random warm-up counts the collector's frames (every env's, every
                               # step's: state.rounds whole rounds so far), not the stored ones
                               warmup_frames=max(0, cfg.agent.warmup_frames
                                                 - state.rounds * cfg.env.num_envs * cfg.env.episode_steps))
    publish = weight_publisher(collector, agent.policy)
    if resumed is not None:  # after the collector's own first reset, as in the uninterrupted run
        torch.set_rng_state(resumed["rng"]["torch"])
        env.base_env.rng.set_state(resumed["rng"]["env"])
    writer = MetricsWriter(out_dir / "metrics.csv", metrics_columns(agent.loss_names, dual is not None),
                           keep_rows=state.episodes)
    if resumed is not None:  # the scalars of episodes past the checkpoint are logged again below
        trim_scalar_logs(out_dir / "logs", state.episodes)
    logger = make_logger(cfg.logger, out_dir, f"{stage.name}_s{cfg.seed}")
    bar = _progress(cfg.train.progress, stage.episodes, state.episodes, stage.name)
    update = make_update(agent, cfg.agent.grad_clip, cfg.agent.compile, first_update=state.updates,
                         **update_options(rb))

    # Run the rounds: collect and update, log, validate, promote or stop, checkpoint
    t0, last_ckpt = time.perf_counter() - state.wall_s, state.episodes
    tracker = _RoundTracker(cfg.env.num_envs, float(face["loc"][1]), float(face["scale"][1]), travel=dual is not None)
    if dual is not None:  # the multiplier prices the first round: lambda_0, or the checkpoint's
        env.base_env.set_travel_weight(dual.weight)
    with _closing(collector, logger, bar):
        batches = iter(collector)
        while not state.done:
            tracker.start(min(cfg.env.num_envs, stage.episodes - state.episodes))
            collector.reset()  # every round starts from a reset (see the module docstring)
            losses = _collect_round(batches, publish, tracker, rb, agent, update, cfg, state)
            rows = _log_round(tracker, losses, time.perf_counter() - t0, stage, agent, state, writer, logger, bar,
                              dual=_dual_step(dual, tracker, env.base_env))
            keep.observe(state.returns, len(rows), agent.actor)
            _validate_and_conclude(stage, agent, action_spec, state, len(rows), logger, keep, face)
            if state.done or state.episodes - last_ckpt >= cfg.train.checkpoint_every:
                _checkpoint(out_dir / "checkpoint.pt", stage, agent, rb, env, state, signature, config_dict, keep,
                            dual=dual)
                last_ckpt = state.episodes
            if on_round is not None:
                on_round(state.state_dict())

    # Export the kept policy (the last agent, or train.keep's) and the stage's summary
    _export(out_dir, agent, keep, action_spec, cfg, face)
    _write_stage_json(out_dir, stage, state, keep)
    return _result(out_dir, state, keep)


# ------------------------------------------------------------------------------ factories
def make_stage_env(cfg: TrainConfig, seed: int):
    """The stage's batched training env (``envs.make_env``) on its plant and valve."""
    return make_env(cfg.env, cfg.reward, plant_kind=cfg.plant.kind, k=cfg.plant.k, T=cfg.plant.T, L=cfg.plant.L,
                    f_s=cfg.valve.fS, f_d=cfg.valve.fD, sim_dt=cfg.sim.dt, agent_dt=cfg.agent.dt,
                    disturbances=make_disturbances(cfg.noise), seed=seed, io=stage_policy_io(cfg),
                    valve_clip=cfg.valve.clip, valve_boundary=cfg.valve.boundary)


def stage_policy_io(cfg: TrainConfig) -> PolicyIO:
    """The stage's observation kind and action map (``obs=``, ``action=``; the PI on the stage's plant)."""
    return policy_io(cfg.obs, cfg.action, cfg.plant)


def make_keep_rule(cfg: TrainConfig) -> KeptAgent:
    """The stage's ``train.keep`` rule (``training.keep``); ``train.keep_window`` episodes."""
    t = cfg.train
    return KeptAgent(t.keep, t.keep_at, t.keep_stop_at, t.keep_window)


def make_collector(env, policy, collect_steps: int, episode_steps: int, *, rounds_left: int,
                   warmup_frames: int) -> Collector:
    """TorchRL's ``Collector`` in batches of ``collect_steps`` steps of every env, for the rounds left.

    A round of ``episode_steps / collect_steps`` batches is one episode per env of the batched
    ``env``, from a reset at its start; ``warmup_frames`` random-action frames come first.
    """
    n_envs = env.batch_size[0]
    return Collector(env, policy, frames_per_batch=n_envs * collect_steps,
                     total_frames=max(1, rounds_left) * n_envs * episode_steps, init_random_frames=warmup_frames)


def weight_publisher(collector: Collector, policy: torch.nn.Module) -> Callable[[], None]:
    """What hands the agent's updated weights to ``collector`` after a batch's updates.

    TorchRL's ``Collector.update_policy_weights_()`` copies the weights of the policy it was given
    into the policy it acts through. When it acts through the given policy itself (same device, no
    cast: every parameter and buffer it acts through is one of ``policy``'s tensors), that copy
    writes each tensor onto itself and changes nothing, at about 0.3 ms a call, which the author's
    schedule (one frame a batch, ``reading=author_schedule``) pays at every agent step: about 8 %
    of its wall time (measured). Nothing is called then (the same run, bit for bit: tested);
    otherwise the collector's own update.
    """
    acting = collector.policy
    tensors = [*acting.parameters(), *acting.buffers()] if isinstance(acting, torch.nn.Module) else []
    own = {id(t) for t in (*policy.parameters(), *policy.buffers())}
    if tensors and all(id(t) in own for t in tensors):
        return lambda: None
    return collector.update_policy_weights_


def network_signature(cfg: TrainConfig, action_spec) -> dict[str, Any]:
    """What a checkpoint must match to be loaded into this run (and what ``policy.pt`` declares).

    ``action_low``/``action_high`` are the spec's bounds, ``-inf``/``inf`` for an unbounded spec
    (``env.command_map=identity`` with ``valve.clip=false``); ``obs_loc``/``obs_scale`` are what the
    networks see the observation through (the ``obs=`` kind's full normalisation, or the identity
    with ``env.obs_norm=false``); the observation kind and the action map are ``PolicyIO.signature``'s.
    """
    io = stage_policy_io(cfg)
    unbounded = isinstance(action_spec, Unbounded)
    loc, scale = observation_affine(cfg.env, io)
    return {
        "observation_shape": [io.width],
        "action_shape": list(action_spec.shape),
        "action_low": -math.inf if unbounded else float(action_spec.space.low.min()),
        "action_high": math.inf if unbounded else float(action_spec.space.high.max()),
        "algo": cfg.algo.name,
        "actor_hidden": list(cfg.agent.actor.hidden),
        "actor_activation": cfg.agent.actor.activation,
        "actor_head": cfg.agent.actor.head,
        "critic_state_cells": list(cfg.agent.critic.state_cells),
        "critic_action_cells": int(cfg.agent.critic.action_cells),
        "obs_loc": [float(v) for v in loc],
        "obs_scale": [float(v) for v in scale],
        "exploration_kind": cfg.exploration.kind,
        "command_map": cfg.env.command_map,
        "obs_norm": bool(cfg.env.obs_norm),
        "error_integral": cfg.env.error_integral,
        **io.signature(),
    }


def _declared(face: dict) -> dict:
    """The export face's keywords other than ``loc`` and ``scale``."""
    return {k: v for k, v in face.items() if k not in ("loc", "scale")}


# --------------------------------------------------------------------- the steps of a round
def _collect_round(batches: Iterator, publish: Callable[[], None], tracker: _RoundTracker, rb, agent: Agent, update,
                   cfg: TrainConfig, state: TrainingState) -> dict[str, float]:
    """One round's batches, each stored and followed by its updates (then ``publish``ed to the
    collector, :func:`weight_publisher`); the round's mean losses.

    A loss is averaged over the updates that computed it (TD3's actor loss: every ``policy_delay``-th).
    """
    a = cfg.agent
    sums, counts = [0.0] * len(agent.loss_names), [0] * len(agent.loss_names)
    for _ in range(cfg.env.episode_steps // a.collect_steps):
        batch = next(batches, None)
        if batch is None:
            raise RuntimeError("the collector ran out of frames before the stage's budget")
        # Store the batch's valid transitions: the round's episode of each active env
        stored = batch[tracker.add(batch)].select(*agent.in_keys)  # only what the loss reads
        rb.extend(stored)
        frames = stored.numel()
        state.frames += frames

        # Update the agent: utd updates per collected frame
        n_up = int(round(a.utd * frames)) if len(rb) >= a.batch_size else 0
        for losses in replay_updates(rb, update, n_up, a.batch_size, agent.in_keys, blocks=agent.fast_path):
            for i, loss in enumerate(losses):
                if loss is not None:  # None: its phase did not run in this update
                    sums[i], counts[i] = sums[i] + loss, counts[i] + 1
        state.updates += n_up
        agent.noise.step(frames)
        publish()
    return {name: float(s) / n if n else math.nan for name, s, n in zip(agent.loss_names, sums, counts, strict=True)}


def _dual_step(dual: TravelDual | None, tracker: _RoundTracker, env, agent_envs: slice | None = None) -> dict:
    """The travel budget's round (``training.dual``): the multiplier the round ran at and the round's
    mean travel per step (``DUAL_COLUMNS``), then its dual step, set on the agent's envs for the next
    round; ``{}`` without a budget."""
    if dual is None:
        return {}
    logged = {"travel_weight": dual.weight, "travel_per_step": tracker.travel_per_step()}
    dual.update(logged["travel_per_step"])
    env.set_travel_weight(dual.weight, envs=agent_envs)  # agent_envs: one agent's slice of a stack's env
    return logged


def _log_round(tracker: _RoundTracker, losses: dict[str, float], wall: float, stage: StageSpec, agent: Agent,
               state: TrainingState, writer: MetricsWriter, logger, bar, dual: dict | None = None) -> list[dict]:
    """Count the round's episodes and log them: ``metrics.csv``, the scalar logger, the bar.

    ``dual``: the travel budget's entries of the round (``_dual_step``), in every row and logged.
    """
    state.rounds += 1
    sigma_pct = stage.cfg.exploration.sigma_pct * float(agent.noise.noise_scale)
    dual = dual or {}
    rows = []
    for ep in tracker.episodes():
        state.episodes += 1
        state.returns.append(ep["return"])
        rows.append({"episode": state.episodes, **ep, "sigma": sigma_pct, **losses, "wall_s": wall,
                     "stage": stage.name, "grade": stage.grade.name, **dual})
    writer.write(rows)
    state.wall_s = wall
    mean_ret = sum(r["return"] for r in rows) / len(rows)
    if logger is not None:
        scalars = {"return": mean_ret, "sigma_pct": sigma_pct, **losses,
                   "mean_abs_error": sum(r["mean_abs_error"] for r in rows) / len(rows), **dual}
        for k, v in scalars.items():
            logger.log_scalar(f"train/{k}", v, step=state.episodes)
    if bar is not None:
        bar.update(len(rows))
        bar.set_postfix(ret=f"{mean_ret:.0f}", sigma=f"{sigma_pct:.3f}%")
    return rows


def _validate_and_conclude(stage: StageSpec, agent: Agent, action_spec, state: TrainingState, n_new: int,
                           logger, keep: KeptAgent, face: dict) -> None:
    """Validate on the fixed scenario when due; promote early, stop by ``train.keep``'s rule, or at the budget."""
    cfg, ep_now = stage.cfg, state.episodes
    every = cfg.train.validate_every
    if ep_now // every != (ep_now - n_new) // every:
        val = _validation(agent.actor, cfg, action_spec, face)
        state.validation = {"episode": ep_now, **val}
        if logger is not None:
            for k, v in val.items():
                logger.log_scalar(f"val/{k}", v, step=ep_now)
        log.info("%s episode %d: return %.1f, validation IAE %.1f, settling %.0f s", stage.name, ep_now,
                 sum(state.returns[-n_new:]) / n_new, val["iae"], val["settling_time_s"])
    reason = _promotion(state.returns, stage.promote_at, stage.promote_window, n_new)
    stop = keep.stop_reason(state.returns, n_new) if reason is None else None
    finished = ep_now >= stage.episodes or reason is not None or stop is not None
    if reason is not None:
        state.promoted, state.reason = True, reason
        log.info("stage %s promoted at episode %d: %s", stage.name, ep_now, reason)
    elif stop is not None:
        state.stopped, state.reason = True, stop
        log.info("stage %s stopped at episode %d: %s", stage.name, ep_now, stop)
    elif finished:
        state.reason = f"budget of {stage.episodes} episodes reached"
    state.done = finished
    if finished and (state.validation.get("episode") != ep_now or keep.actor_state is not None):  # the kept policy's
        state.validation = {"episode": ep_now, **_validation(keep.actor(agent.actor), cfg, action_spec, face)}


def _validation(actor, cfg: TrainConfig, action_spec, face: dict) -> dict[str, float]:
    """The fixed validation scenario: a step on the stage's plant (at rest, no bias), with ``actor``,
    on ``sim.device``."""
    t = cfg.train
    module = exported_module(actor, action_spec=action_spec, agent_dt=cfg.agent.dt, **face)
    plant = make_plant(cfg.plant, cfg.valve, cfg.sim.dt, device=resolve_device(cfg.sim.device))
    res = simulate(plant, policy_controller(module, cfg.agent.dt), Waveform.constant(t.validation_r), Disturbances(),
                   h=cfg.sim.dt, duration=t.validation_duration, seed=0, y0=t.validation_y0, step_response=True)
    return {k: float(res.metrics[k][0]) for k in ("iae", "settling_time_s", "overshoot_pct", "valve_travel")}


def _promotion(returns: list[float], threshold: float | None, window: int, n_new: int = 1) -> str | None:
    """The promotion rule: the mean return over a full window of ``window`` episodes reaches ``threshold``.

    It is checked at each of the ``n_new`` episodes of the round just played (the first that
    reaches it is named; the stage ends with the round, whose episodes are played). Checked at the
    round's end alone it was the mean of disjoint blocks of ``env.num_envs`` episodes, not the
    running mean SPEC's rule reads, and missed a window inside a round.
    """
    if threshold is None:
        return None
    for k in range(max(window, len(returns) - n_new + 1), len(returns) + 1):  # k: 1-based episode
        mean = sum(returns[k - window:k]) / window
        if mean >= threshold:
            return f"mean return {mean:.1f} over episodes {k - window + 1}-{k} reached promote_at = {threshold:g}"
    return None


class _RoundTracker:
    """Follows each env's episode through the batches of a round.

    The round's episode of env ``i`` runs from the round's reset to its first ``done``; the steps
    after it (an auto-reset partial episode) and the envs beyond the round's quota are not valid.
    """

    def __init__(self, n_envs: int, loc_e: float, scale_e: float, travel: bool = False):
        self.E, self.loc_e, self.scale_e, self.travel = n_envs, loc_e, scale_e, travel

    def start(self, n_active: int) -> None:
        E = self.E
        self.active = torch.arange(E) < n_active
        self.ended = torch.zeros(E, dtype=torch.bool)
        self.ret = torch.zeros(E)
        self.steps = torch.zeros(E, dtype=torch.int64)
        self.abs_e = torch.zeros(E, dtype=torch.float64)
        self.terminated = torch.zeros(E, dtype=torch.bool)
        self.travel_sum = torch.zeros((), dtype=torch.float64)  # the valid frames' valve travel, %
        self.frames = 0

    def add(self, batch: TensorDict) -> torch.Tensor:
        """Account for a ``(E, S)`` batch; returns its valid-step mask (on the batch's device)."""
        done = batch["next", "done"][..., 0]
        if self.ended.device != done.device:  # the env's (CUDA): the round's counters follow the batches
            for name in ("active", "ended", "ret", "steps", "abs_e", "terminated", "travel_sum"):
                setattr(self, name, getattr(self, name).to(done.device))
        before_first = (done.cumsum(1) - done.to(torch.int64)) == 0
        valid = before_first & ~self.ended[:, None] & self.active[:, None]
        e = batch["next", "observation"][..., 1].to(torch.float64) * self.scale_e + self.loc_e
        self.abs_e += (e.abs() * valid).sum(1)
        if self.travel:  # the travel budget's measure (training.dual): the frames the agent stores
            self.travel_sum += (batch["next", "valve_travel"][..., 0].to(torch.float64) * valid).sum()
            self.frames += int(valid.sum())
        ends = valid & done  # the step where the round's episode ends, if in this batch
        has_end = ends.any(1)
        j = ends.to(torch.int8).argmax(1)[:, None]
        self.ret = torch.where(has_end, batch["next", "episode_reward"][..., 0].gather(1, j)[:, 0], self.ret)
        self.steps = torch.where(has_end, batch["next", "step_count"][..., 0].gather(1, j)[:, 0], self.steps)
        self.terminated |= has_end & batch["next", "terminated"][..., 0].gather(1, j)[:, 0]
        self.ended |= has_end
        return valid

    def travel_per_step(self) -> float:
        """The round's mean valve travel per agent step over its valid frames, %."""
        if not self.frames:
            raise RuntimeError("travel_per_step: the round has no valid frames")
        return float(self.travel_sum) / self.frames

    def episodes(self) -> list[dict]:
        if not bool(self.ended[self.active].all()):
            raise RuntimeError("a round ended before every active env finished its episode")
        return [{"return": float(self.ret[i]), "steps": int(self.steps[i]),
                 "mean_abs_error": float(self.abs_e[i] / max(int(self.steps[i]), 1)),
                 "terminated": bool(self.terminated[i])} for i in range(self.E) if self.active[i]]


# ------------------------------------------------------------------- checkpoints and files
def resumed_checkpoint(out_dir: Path, resume: bool) -> dict | None:
    """This stage's own checkpoint when resuming and there is one, else None."""
    ckpt_path = out_dir / "checkpoint.pt"
    return load_checkpoint(ckpt_path) if resume and ckpt_path.exists() else None


def _checkpoints_to_restore(out_dir: Path, resume: bool, init_from,
                            resumed: dict | None) -> tuple[dict | None, dict | None]:
    """``(resumed, warm)``: this stage's own checkpoint when resuming (``resumed``, read by
    :func:`resumed_checkpoint`), else a warm start's. A fresh stage refuses a directory that
    already holds results (``guard_fresh``).
    """
    if resumed is None:
        if resume:
            _discard_unsaved_start(out_dir)
        guard_fresh(out_dir, STAGE_FILES)
    warm = load_checkpoint(init_from) if init_from is not None and resumed is None else None
    return resumed, warm


def _restore(source: dict | None, signature: dict, agent: Agent, rb, state: TrainingState, *, resumed: bool,
             carry_replay: bool, where, dual: TravelDual | None = None) -> None:
    """Load a checkpoint's agent (and replay buffer, and counters when resuming) after its signature check.

    A travel budget's multiplier comes with the agent, on a warm start too (``training.dual``).
    """
    if source is None:
        return
    check_signature({**SIGNATURE_DEFAULTS, **source["signature"]}, signature, where)
    agent.load_state_dict(source)
    if dual is not None:
        dual.load_state_dict(source.get("travel_dual"))
    if resumed or carry_replay:
        load_replay(rb, source["replay"])
    if resumed:
        state.load_state_dict(source["counters"])


@contextlib.contextmanager
def _closing(collector: Collector, logger, bar):
    """Shut the collector down and close the logger and the progress bar, however the rounds end."""
    try:
        yield
    finally:
        collector.shutdown()
        if logger is not None:
            close_logger(logger)
        if bar is not None:
            bar.close()


def _checkpoint(path: Path, stage: StageSpec, agent: Agent, rb, env, state: TrainingState,
                signature: dict, config_dict: dict | None, keep: KeptAgent, *, agent_state: dict | None = None,
                rng: dict | None = None, dual: TravelDual | None = None) -> None:
    """``agent_state`` and ``rng``: given by stacked agents (``training.agents``), else read here;
    ``dual``: the travel budget's multiplier (``training.dual``), saved only with a budget."""
    save_checkpoint(path, {
        **({"travel_dual": dual.state_dict()} if dual is not None else {}),
        **(agent_state if agent_state is not None else agent.state_dict()), "replay": dump_replay(rb),
        "kept": keep.state_dict(),
        "rng": rng if rng is not None else {"torch": torch.get_rng_state(), "env": env.base_env.rng.get_state()},
        "counters": state.state_dict(), "signature": signature, "config": config_dict or {},
        "policy_io": env.base_env.io.as_dict(),  # the PI's gains too (stage by stage), for agents.rebuild
        "stage": {"name": stage.name, "grade": stage.grade.name, "episodes": stage.episodes},
    })


def _already_finished(stage: StageSpec, state: TrainingState, agent: Agent, action_spec, out_dir: Path,
                      keep: KeptAgent, face: dict) -> StageResult:
    """A finished stage's result; what a kill after its final checkpoint left unwritten is exported now.

    The final checkpoint is written before ``policy.pt`` and ``stage.json``; the agent (and the kept
    actor) restored from it is the one that would have exported them, so they come out as they would have.
    """
    log.info("stage %s already finished (%s)", stage.name, state.reason)
    if not state.validation:  # checkpoints from before the final validation
        state.validation = {"episode": state.episodes, **_validation(keep.actor(agent.actor), stage.cfg, action_spec,
                                                                     face)}
    missing = [name for name in ("policy.pt", "stage.json") if not (out_dir / name).is_file()]
    if "policy.pt" in missing:
        _export(out_dir, agent, keep, action_spec, stage.cfg, face)
    if "stage.json" in missing:
        _write_stage_json(out_dir, stage, state, keep)
    if missing:
        log.warning("stage %s: finished, but %s had not been written (killed after its final checkpoint); "
                    "exported from that checkpoint now", stage.name, " and ".join(missing))
    return _result(out_dir, state, keep)


def _export(out_dir: Path, agent: Agent, keep: KeptAgent, action_spec, cfg: TrainConfig, face: dict) -> None:
    """``policy.pt``: the kept policy (the last agent, or ``train.keep``'s) behind its declared face."""
    agent.export(out_dir / "policy.pt", action_spec=action_spec, agent_dt=cfg.agent.dt, actor=keep.actor(agent.actor),
                 obs_loc=face["loc"], obs_scale=face["scale"], **_declared(face))


def _write_stage_json(out_dir: Path, stage: StageSpec, state: TrainingState, keep: KeptAgent) -> None:
    counters = {k: v for k, v in state.state_dict().items() if k != "returns"}
    atomic_write_json(out_dir / "stage.json", {"stage": stage.name, "grade": OmegaConf.to_container(
        OmegaConf.structured(stage.grade)), **counters, **keep.summary()})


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


def _result(out_dir: Path, state: TrainingState, keep: KeptAgent) -> StageResult:
    return StageResult(out_dir=out_dir, episodes=state.episodes, frames=state.frames, updates=state.updates,
                       wall_s=state.wall_s, promoted=state.promoted, reason=state.reason,
                       returns=list(state.returns), validation=dict(state.validation),
                       kept_episode=keep.episode if keep.active else None)


def _rounds(episodes: int, num_envs: int) -> int:
    return max(1, math.ceil(episodes / num_envs))


def _progress(enabled: bool, total: int, initial: int, name: str):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc=name, unit="ep", dynamic_ncols=True)
