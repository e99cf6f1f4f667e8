"""N agents trained in one process (``train.agents=N``, ``train.axes``), laid out as N separate runs.

``run_agents`` trains every agent of a :class:`~valve_torchrl.training.plan.TrainPlan` with
``agents`` together, stage by stage; ``train_agents_stage`` is ``training.stage.train_stage``'s
recipe for N agents:

- **one env**: an ``AgentsValveEnv`` of ``N x env.num_envs`` envs; agent ``i`` owns envs
  ``[i E, (i + 1) E)``, drawn from its own generator, seeded as its separate run seeds its env;
- **N agents**, each built by ``make_agent`` right after ``torch.manual_seed`` of its own seed,
  as its separate run builds it (so its networks start the same), then stacked
  (``agents.stacking``): one compiled update for all N, per-agent Adam, clipping and targets;
- **per-agent RNG streams**: what a separate run draws from the global RNG after building its
  agent (exploration noise, replay indices, CAPS's spatial perturbations, TD3's target
  smoothing noise) agent ``i`` draws from a ``torch.Generator`` that starts from that same
  state, in the same order (:class:`AgentStreams`; on CUDA the device's draws have a generator
  of their own, seeded with the agent's seed, and the replay indices stay on the CPU's);
- **per-agent replay**: one ``TensorDictReplayBuffer`` per agent (its own ``LazyTensorStorage``,
  its sampler drawing from the agent's stream), one block of indices per agent per batch;
- **per-agent counts**: each agent stores its own valid frames and does ``utd x frames`` updates
  after each batch; in a block of updates an agent with none left is masked (no step at all);
  TD3's delayed actor phase runs on each agent's own update count (from its ``updates``, so a
  resumed agent keeps its rhythm), and each loss is averaged over the updates that computed it;
- **per-agent travel budget** (``reward.travel_budget``, ``training.dual``): each agent's multiplier
  steps from its own envs' travel and prices only its own envs (``ValveEnv.set_travel_weight``);
- **per-agent promotion and stop**: an agent whose stage ends (its budget, or its promotion
  rule) sits out the rest of the stage; the stack moves to the next stage when every agent has
  finished this one. A resumed agent whose checkpoint is a round ahead of the others (a kill
  between two agents' checkpoints) sits out until they catch up, its streams kept as they were.

So agent ``i`` of an N-agent run is its separate run, seed ``seed + i``, bit for bit, with
``train.agents_matmul=per_agent`` (the default; tested for N = 4 against separate runs, DDPG,
and for N = 2 with ``algo=td3``, eager and compiled, and ``algo=sac``, eager: compiled SAC stacks
are refused, ``check_stackable``);
``batched`` trades that for speed (``agents.stacking``).

Layout (each agent's directory is what its separate run writes, so the report, the sweep and
seeds aggregates, the stability app and a single-agent ``resume=true`` read it unchanged)::

    <run dir>/agents.json                     every agent: its directory, seed, axis values
    <run dir>/<i>_<overrides>/                e.g. 0_seed:0, 7_reward.scale:10.0+seed:2
        training.json  policy.pt  [learning_curves.png]  .hydra/  (written by the train app)
        checkpoint.pt  metrics.csv  stage.json  logs/      (one stage)
        stages/NN_<grade>/{checkpoint.pt, policy.pt, metrics.csv, stage.json, logs/}   (curriculum)

``agents.json`` holds no ``seed`` of its own and there is no ``training.json`` at the top: a
seeds study finds the N runs, not N + 1.
"""

from __future__ import annotations

import logging
import math
import statistics
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torchrl.data import RandomSampler

from valve_torchrl.agents.builder import forget_graphs_unless, make_agent
from valve_torchrl.agents.caps import caps_enabled
from valve_torchrl.agents.export import export_face
from valve_torchrl.agents.fast_path import fast_path_enabled
from valve_torchrl.agents.stacking import (
    MATMULS,
    AgentsPolicy,
    AgentStack,
    make_agents_update,
    stack_agents,
    standalone_copy,
)
from valve_torchrl.config import ConfigError, TrainConfig
from valve_torchrl.envs.agents_env import make_agents_env
from valve_torchrl.io import atomic_write_json, guard_fresh, read_json, same_json
from valve_torchrl.simulation import make_disturbances, resolve_device
from valve_torchrl.training.curriculum import (
    CurvesPlotter,
    _started,
    finish_run,
    finished_record,
    new_summary,
    plan_stages,
    stage_dir_of,
    stage_summary,
)
from valve_torchrl.training.dual import make_travel_dual
from valve_torchrl.training.loggers import MetricsWriter, close_logger, make_logger
from valve_torchrl.training.plan import AGENTS_FILE, TrainPlan
from valve_torchrl.training.replay import make_replay_buffer, prioritized_sampler
from valve_torchrl.training.resume import (
    announce_fresh_start,
    apply_learning_rates,
    check_resume,
    check_resume_agents,
    check_resume_layout,
    continue_to_budget,
    learning_rates,
    lr_keys,
    trim_scalar_logs,
)
from valve_torchrl.training.stage import (
    STAGE_FILES,
    StageResult,
    StageSpec,
    _already_finished,
    _checkpoint,
    _checkpoints_to_restore,
    _declared,
    _dual_step,
    _log_round,
    _progress,
    _restore,
    _result,
    _rounds,
    _RoundTracker,
    _validate_and_conclude,
    _write_stage_json,
    make_collector,
    make_keep_rule,
    metrics_columns,
    network_signature,
    resumed_checkpoint,
    stage_policy_io,
    weight_publisher,
)
from valve_torchrl.training.state import TrainingState

log = logging.getLogger(__name__)

__all__ = ["AGENTS_FILE", "RUN_FILES", "run_agents", "train_agents_stage"]

#: What a run directory of several agents holds at its top (besides the agents' directories).
RUN_FILES = (AGENTS_FILE,)


# ---------------------------------------------------------------------------- the run
def run_agents(plan: TrainPlan, out_dir: str | Path, *, on_round: Callable | None = None,
               on_start: Callable | None = None,
               on_agent_dir: Callable[[int, Path], None] | None = None,
               plot_curves: CurvesPlotter | None = None) -> dict[str, Any]:
    """Train the agents of ``plan`` together into ``out_dir`` (see the module doc); the summary.

    Parameters
    ----------
    on_round : callable, optional
        Called after each round with the list of every agent's counters (tests interrupt runs).
    on_start : callable, optional
        Called with the ``AgentStack`` of each stage, before any collection.
    on_agent_dir : callable, optional
        ``(index, directory)`` of each agent once its directory may be written (the train app
        writes each agent's ``.hydra/`` provenance there).
    plot_curves : callable, optional
        Draws each agent's ``learning_curves.png`` (``training.curriculum.finish_run``).

    Returns
    -------
    dict
        ``agents`` (each agent's ``training.json`` content), ``objective`` (the median of the
        agents' validation IAEs, what a hyperparameter search minimises) and ``wall_s``.
    """
    out_dir = Path(out_dir)
    runs = plan.agents
    stages = [plan_stages(run.plan) for run in runs]
    typed = runs[0].plan.cfg
    check_stackable(plan)
    forget_graphs_unless(plan.graph_signature)  # another run's compiled graphs would be reused
    if typed.threads:
        torch.set_num_threads(typed.threads)
    dirs = [out_dir / run.name for run in runs]
    single = typed.curriculum.stages is None
    listing = {"n_agents": len(runs), "agents_matmul": plan.cfg.train.agents_matmul,
               "curriculum": typed.curriculum.name,
               "axes": {key: list(values) for key, values in plan.cfg.train.axes.items()},
               "agents": [{"index": run.index, "dir": run.name, **run.values} for run in runs]}
    if not typed.resume:
        guard_fresh(out_dir, (*STAGE_FILES, "stages", "training.json", *RUN_FILES))
        for d in dirs:
            guard_fresh(d, (*STAGE_FILES, "stages", "training.json"))
    else:
        check_resume_agents(out_dir, listing)
        for d, st in zip(dirs, stages, strict=True):
            check_resume_layout(d, [stage_dir_of(d, x, single) for x in st], single)
            announce_fresh_start(d)
    if not (out_dir / AGENTS_FILE).exists():  # first: a re-run finds it, and refuses or resumes
        atomic_write_json(out_dir / AGENTS_FILE, {**listing, "finished": False})
    for run, d in zip(runs, dirs, strict=True):
        d.mkdir(parents=True, exist_ok=True)
        if on_agent_dir is not None:
            on_agent_dir(run.index, d)
    t0 = time.perf_counter()
    summaries = [new_summary(run.plan.cfg) for run in runs]
    prev: list[Path | None] = [Path(typed.init_from) if typed.init_from else None] * len(runs)
    for k in range(len(stages[0])):
        stage_k = [s[k] for s in stages]
        dirs_k = [stage_dir_of(d, st, single) for d, st in zip(dirs, stage_k, strict=True)]
        later = [stage_dir_of(d, st, single) for d, s in zip(dirs, stages, strict=True) for st in s[k + 1:]]
        results = train_agents_stage(
            stage_k, dirs_k, init_from=prev, carry_replay=typed.curriculum.carry_replay and k > 0,
            resume=typed.resume, matmul=plan.cfg.train.agents_matmul, on_round=on_round, on_start=on_start,
            config_dicts=[run.plan.resolved for run in runs], may_extend=not any(_started(d) for d in later))
        for summary, st, res in zip(summaries, stage_k, results, strict=True):
            summary["stages"].append(stage_summary(st, res))
        prev = [d / "checkpoint.pt" for d in dirs_k]
    # Resumed once finished, a stack trains nothing: its records and its listing stay as written
    prior = (read_json(out_dir / AGENTS_FILE) or {}) if typed.resume else {}  # unreadable: rewritten
    kept = [finished_record(d, summary) is not None for d, summary in zip(dirs, summaries, strict=True)]
    done = [finish_run(d, run.plan.cfg, s, summary, t0, plot_curves)
            for d, run, s, summary in zip(dirs, runs, stages, summaries, strict=True)]
    for entry, d in zip(listing["agents"], done, strict=True):
        entry.update(objective=d["objective"]["value"], final_return=d["final_return"])
    if all(kept):  # nothing trained: the agents' records hold the stack's time (they share its clock)
        wall = max(d["wall_s"] for d in done)
    else:  # this process's time, plus the earlier one's when a raised budget trained a finished run on
        wall = (prior.get("wall_s", 0.0) if prior.get("finished") else 0.0) + time.perf_counter() - t0
    same = all(kept) and prior.get("finished") and same_json(prior.get("agents"), listing["agents"])
    if not same:  # (a kill between the agents' records and the listing leaves the listing to write)
        atomic_write_json(out_dir / AGENTS_FILE, {**listing, "finished": True, "wall_s": wall})
    # (a record read back holds a NaN objective as None)
    objectives = [math.nan if d["objective"]["value"] is None else d["objective"]["value"] for d in done]
    return {"agents": done, "objective": {"name": "validation_iae", "value": _median(objectives)}, "wall_s": wall}


#: What the stack trains only at these values, by key (every ``ALGORITHMS`` builder that declares
#: its stacking seams: DDPG, TD3, SAC). Refused rather than half supported; a Hydra multirun job
#: meanwhile. The env-side switches (``obs=`` kinds,
#: ``action=`` maps, the wear weights, every key of the author-code readings: the actor's linear
#: head, the command map, the reset, the observation normalisation, the error integral, the valve
#: model, ``train.keep``) are trained by the stack, each agent its separate run, bit for bit
#: (``tests/integration/test_agents.py``): they live in the env, in each agent's own modules
#: (its actor's layers, its noise, its keep rule) or in the shapes of every agent alike.
STACK_ONLY = {
    "algo.name": ("ddpg", "td3", "sac"),
}


def _get(cfg, key: str):
    for part in key.split("."):
        cfg = getattr(cfg, part)
    return cfg


def check_stackable(plan: TrainPlan) -> None:
    """Refuse what the stack does not do (``ConfigError`` naming the key)."""
    cfg = plan.cfg
    for stage_cfg in plan.stage_cfgs:
        other = {key: _get(stage_cfg, key) for key, only in STACK_ONLY.items() if _get(stage_cfg, key) not in only}
        if other:
            named = ", ".join(f"{key}={value!r} (only {' or '.join(map(repr, STACK_ONLY[key]))})"
                              for key, value in other.items())
            raise ConfigError(f"train.agents > 1 does not train this yet: {named}; train these as "
                              "separate runs (a Hydra multirun, -m seed=...)")
        # CAPS stacks bit for bit in eager mode only: compiled, Inductor fuses the backward of the
        # terms' per-sample norms over (N, B) otherwise than over one agent's (B,), a last-bit
        # difference in the gradients (measured, tests/unit/test_stacking.py). Refused, not inexact.
        # SAC stacks bit for bit in eager mode only: compiled, Inductor gives the separate run's two
        # reparameterisation draws their seeds in the other order (the actor's first), and with
        # that order matched the stacked update still rounds otherwise on some updates (3e-8 on
        # the actor loss, 1e-9 to 2e-7 on a parameter after 5 updates, with a learned alpha or a
        # fixed alpha = 1, so not the temperature's exp; measured 2026-12-16, not traced further):
        # refused, not inexact, as CAPS is.
        if stage_cfg.algo.name == "sac" and stage_cfg.agent.compile:
            raise ConfigError("algo=sac with agent.compile=true: the compiled SAC update of stacked agents rounds "
                              "differently from a separate run's (train.agents > 1); set agent.compile=false (each "
                              "agent then equals its eager separate run, bit for bit), or train separate runs")
        if caps_enabled(stage_cfg.agent.caps) and stage_cfg.agent.compile:
            raise ConfigError("agent.caps with agent.compile=true: the compiled CAPS terms of stacked agents round "
                              "differently from a separate run's (train.agents > 1); set agent.compile=false (each "
                              "agent then equals its eager separate run, bit for bit), or train separate runs")
    if cfg.train.agents_matmul not in MATMULS:
        raise ConfigError(f"train.agents_matmul must be one of {list(MATMULS)}, got {cfg.train.agents_matmul!r}")
    if cfg.agent.warmup_frames:
        raise ConfigError(f"agent.warmup_frames must be 0 with several agents, got {cfg.agent.warmup_frames}: the "
                          "collector's random warm-up actions draw from one global stream, not one per agent")
    if prioritized_sampler(cfg.agent.sampler):  # by its class: refused before anything is built or written
        raise ConfigError("agent.sampler: a prioritized sampler is not supported with several agents yet "
                          f"({cfg.agent.sampler['_target_']}); train separate runs")
    if "reward.scale" in cfg.train.axes and cfg.reward.clip is not None:
        raise ConfigError("train.axes: reward.scale has no effect under reward.clip (the clip replaces the scaling)")
    if "reward.travel_dual_lr" in cfg.train.axes and cfg.reward.travel_budget is None and \
            "reward.travel_budget" not in cfg.train.axes:
        raise ConfigError("train.axes: reward.travel_dual_lr has no effect without reward.travel_budget (the "
                          "multiplier it steps exists only under a budget)")


def _median(values: Sequence[float]) -> float:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return statistics.median(finite) if finite else math.nan


# -------------------------------------------------------------------------- the stage
def train_agents_stage(
    stages: Sequence[StageSpec],
    out_dirs: Sequence[Path],
    *,
    init_from: Sequence[Path | None],
    carry_replay: bool = False,
    resume: bool = False,
    matmul: str = "per_agent",
    on_round: Callable | None = None,
    on_start: Callable | None = None,
    config_dicts: Sequence[dict] | None = None,
    may_extend: bool = True,
) -> list[StageResult]:
    """Train one stage of N agents, agent ``i`` into ``out_dirs[i]`` (see the module doc).

    ``stages[i]`` is agent ``i``'s stage (its config: its seed, its axis values); the stages
    agree in everything else. Arguments as ``train_stage``'s, one per agent.
    """
    n, cfg = len(stages), stages[0].cfg
    cfgs = [st.cfg for st in stages]
    out_dirs = [Path(d) for d in out_dirs]
    # Every agent's checkpoint is checked (the same config, and its history) before any agent's
    # directory is touched: a refused resume changes nothing, in no agent's directory
    resumed_all = [resumed_checkpoint(d, resume) for d in out_dirs]
    for i, resumed in enumerate(resumed_all):
        if resumed is not None:
            check_resume(resumed, out_dirs[i] / "checkpoint.pt", config_dicts[i] if config_dicts else None)
    restore = [_checkpoints_to_restore(d, resume, w, c)
               for d, w, c in zip(out_dirs, init_from, resumed_all, strict=True)]
    for d in out_dirs:
        d.mkdir(parents=True, exist_ok=True)
    seeds = [c.seed * 1000 + st.seed_offset for c, st in zip(cfgs, stages, strict=True)]
    device = resolve_device(cfg.env.device)  # auto: CUDA when present

    # Create the env, and each agent from its own seed with its stream, as its separate run does
    env = make_agents_env(cfg.env, [c.reward for c in cfgs], seeds=seeds, plant_kind=cfg.plant.kind, k=cfg.plant.k,
                          T=cfg.plant.T, L=cfg.plant.L, f_s=cfg.valve.fS, f_d=cfg.valve.fD, sim_dt=cfg.sim.dt,
                          agent_dt=cfg.agent.dt, disturbances=make_disturbances(cfg.noise), io=stage_policy_io(cfg),
                          valve_clip=cfg.valve.clip, valve_boundary=cfg.valve.boundary)
    action_spec, io = env.action_spec_unbatched, env.base_env.io
    fast = fast_path_enabled(cfg.agent.fast_path)
    agents, streams = [], []
    for c, seed in zip(cfgs, seeds, strict=True):
        torch.manual_seed(seed)  # networks, noise and replay draws, as in the separate run
        agents.append(make_agent(c.agent, c.exploration, action_spec, fast_path=fast, algo=c.algo, obs_dim=io.width))
        streams.append(AgentStreams.after_build(seed, device))
        if device.type != "cpu":  # before any restore: Adam's load_state_dict puts its state on the parameters' device
            for module in (agents[-1].loss, agents[-1].actor, agents[-1].noise, *agents[-1].networks.values()):
                module.to(device)
    keeps = [make_keep_rule(c) for c in cfgs]
    rbs = [make_replay_buffer(c.agent.buffer_size, c.agent.sampler) for c in cfgs]
    for rb, stream in zip(rbs, streams, strict=True):
        rb.set_rng(stream.replay)
    states = [TrainingState() for _ in range(n)]
    duals = [make_travel_dual(c.reward) for c in cfgs]  # each agent's travel budget's multiplier, or None

    # Restore each agent (its checkpoint, or a warm start), then stack them
    signatures = [{**network_signature(c, action_spec), **a.signature} for c, a in zip(cfgs, agents, strict=True)]
    for i, (resumed, warm) in enumerate(restore):
        configured_lrs = learning_rates(agents[i].optim)
        _restore(resumed or warm, signatures[i], agents[i], rbs[i], states[i], resumed=resumed is not None,
                 carry_replay=carry_replay, where=out_dirs[i] / "checkpoint.pt" if resumed else init_from[i],
                 dual=duals[i])
        if warm is not None:  # a warm start trains with this run's learning rates, not the source's
            apply_learning_rates(agents[i].optim, configured_lrs, init_from[i], lr_keys(cfgs[i].agent, configured_lrs))
        if resumed is not None:  # a raised budget reopens a finished stage; a lowered one is refused
            continue_to_budget(states[i], stages[i].episodes, f"stage {stages[i].name} ({out_dirs[i]})",
                               may_extend=may_extend)
            keeps[i].load_state_dict(resumed.get("kept"))
    faces = [export_face(sig, io, (c.valve.clip, c.valve.boundary))  # what each policy.pt declares
             for sig, c in zip(signatures, cfgs, strict=True)]
    finished = [s.done for s in states]
    if all(finished):
        return [_already_finished(st, s, a, action_spec, d, kp, f)
                for st, s, a, d, kp, f in zip(stages, states, agents, out_dirs, keeps, faces, strict=True)]
    stack = stack_agents(agents, matmul)
    if len({c.agent.gamma for c in cfgs}) > 1:
        stack.set_value_estimator("gamma", [c.agent.gamma for c in cfgs])
    if on_start is not None:
        on_start(stack)

    # Create the collector, the loggers and the update
    E = cfg.env.num_envs
    draws = [s.draws for s in streams]
    policy = AgentsPolicy([a.policy for a in agents], draws, E)
    live = [i for i in range(n) if not finished[i]]
    round_now = min(states[i].rounds for i in live)
    collector = make_collector(env, policy, cfg.agent.collect_steps, cfg.env.episode_steps,
                               # each live agent's rounds still to train, after those it is ahead
                               # (a round short of E episodes, at the end of an earlier budget, counts)
                               rounds_left=max(states[i].rounds - round_now
                                               + _rounds(stages[i].episodes - states[i].episodes, E) for i in live),
                               warmup_frames=0)
    publish = weight_publisher(collector, policy)
    env_rngs = env.base_env.generators
    for i, (resumed, _) in enumerate(restore):
        if resumed is not None:  # after the collector's own first reset, as in the separate run
            streams[i].load_state(resumed["rng"])
            env_rngs[i].set_state(resumed["rng"]["env"])
            trim_scalar_logs(out_dirs[i] / "logs", states[i].episodes)  # logged again below
    # a finished agent's metrics.csv is left as it is (a writer trims and rewrites its file), as alone
    writers = [MetricsWriter(d / "metrics.csv", metrics_columns(a.loss_names, dual is not None), keep_rows=s.episodes)
               if not finished[i] else None
               for i, (d, a, s, dual) in enumerate(zip(out_dirs, agents, states, duals, strict=True))]
    loggers = [make_logger(c.logger, d, f"{st.name}_s{c.seed}") if not finished[i] else None
               for i, (c, d, st) in enumerate(zip(cfgs, out_dirs, stages, strict=True))]
    bar = _progress(cfg.train.progress, stages[0].episodes, min(states[i].episodes for i in live),
                    f"{stages[0].name} x{n}")
    update = make_agents_update(stack, [c.agent.grad_clip for c in cfgs], cfg.agent.compile, draws,
                                first_updates=[s.updates for s in states])

    # Run the rounds in lockstep: collect and update, then per agent log, validate, conclude, checkpoint
    t0 = [time.perf_counter() - s.wall_s for s in states]
    last_ckpt = [s.episodes for s in states]
    trackers = [_RoundTracker(E, float(f["loc"][1]), float(f["scale"][1]), travel=dual is not None)
                for f, dual in zip(faces, duals, strict=True)]
    for i, dual in enumerate(duals):  # each budget's multiplier prices its agent's first round
        if dual is not None:
            env.base_env.set_travel_weight(dual.weight, envs=slice(i * E, (i + 1) * E))
    try:
        batches = iter(collector)
        while not all(s.done for s in states):
            active = [not s.done and s.rounds == round_now for s in states]
            kept = {i: (streams[i].state(), env_rngs[i].get_state())
                    for i in range(n) if not active[i] and not states[i].done}
            for i, (tracker, st, s) in enumerate(zip(trackers, stages, states, strict=True)):
                tracker.start(min(E, st.episodes - s.episodes) if active[i] else 0)
            collector.reset()  # every round starts from a reset (training.stage)
            losses = _collect_round(batches, publish, trackers, rbs, stack, update, cfg, states, active)
            new_rows = []
            for i in (i for i in range(n) if active[i]):
                rows = _log_round(trackers[i], losses[i], time.perf_counter() - t0[i], stages[i], agents[i],
                                  states[i], writers[i], loggers[i], None,
                                  dual=_dual_step(duals[i], trackers[i], env.base_env, slice(i * E, (i + 1) * E)))
                keeps[i].observe(states[i].returns, len(rows), agents[i].actor)
                _validate_and_conclude(stages[i], agents[i], action_spec, states[i], len(rows), loggers[i], keeps[i],
                                       faces[i])
                if states[i].done or states[i].episodes - last_ckpt[i] >= cfgs[i].train.checkpoint_every:
                    _checkpoint(out_dirs[i] / "checkpoint.pt", stages[i], agents[i], rbs[i], env, states[i],
                                signatures[i], config_dicts[i] if config_dicts else None, keeps[i],
                                agent_state=stack.state_dict(i),
                                rng={**streams[i].state(), "env": env_rngs[i].get_state()},
                                dual=duals[i])
                    last_ckpt[i] = states[i].episodes
                new_rows += rows
            for i, (stream_state, env_state) in kept.items():  # sat this round out: as if it had not run
                streams[i].load_state(stream_state)
                env_rngs[i].set_state(env_state)
            round_now += 1
            if bar is not None and new_rows:
                bar.update(len(new_rows) // max(1, sum(active)))
                bar.set_postfix(ret=f"{sum(r['return'] for r in new_rows) / len(new_rows):.0f}", agents=sum(active))
            if on_round is not None:
                on_round([s.state_dict() for s in states])
    finally:
        collector.shutdown()
        for logger in loggers:
            if logger is not None:
                close_logger(logger)
        if bar is not None:
            bar.close()

    # Export each agent's policy and stage summary
    results = []
    for i in range(n):
        if finished[i]:
            results.append(_already_finished(stages[i], states[i], agents[i], action_spec, out_dirs[i], keeps[i],
                                             faces[i]))
            continue
        _export(agents[i], keeps[i], cfgs[i], action_spec, faces[i], out_dirs[i] / "policy.pt")
        _write_stage_json(out_dirs[i], stages[i], states[i], keeps[i])
        results.append(_result(out_dirs[i], states[i], keeps[i]))
    return results


@dataclass
class AgentStreams:
    """One agent's RNG streams.

    ``replay`` is the CPU generator its buffer's sampler draws indices from (TorchRL's samplers
    draw on the CPU, whatever the networks' device). ``draws`` is the generator of its exploration
    noise and its loss's random inputs (SAC's samples, TD3's target smoothing, CAPS's
    perturbations), on the networks' device. On the CPU they are one generator, as the separate
    run draws all of these from its one global RNG, in this order; on CUDA, two.
    """

    replay: torch.Generator
    draws: torch.Generator

    @classmethod
    def after_build(cls, seed: int, device: torch.device) -> AgentStreams:
        """What the agent's separate run's global RNGs hold now, right after ``manual_seed(seed)``
        and building its agent on the CPU."""
        replay = torch.Generator()
        replay.set_state(torch.get_rng_state())
        if device.type == "cpu":
            return cls(replay, replay)
        draws = torch.Generator(device=device)  # nothing has drawn on the device: as manual_seed left it
        draws.manual_seed(seed)
        return cls(replay, draws)

    def state(self) -> dict[str, torch.Tensor]:
        """The checkpoint's ``rng`` entries: ``torch``, the CPU stream (a separate run's
        ``torch.get_rng_state()``), and ``torch_device`` when the draws have their own."""
        out = {"torch": self.replay.get_state()}
        if self.draws is not self.replay:
            out["torch_device"] = self.draws.get_state()
        return out

    def load_state(self, rng: dict) -> None:
        """Restore :meth:`state`'s entries (a CPU checkpoint has no ``torch_device``: the draws
        keep their seeded state)."""
        self.replay.set_state(rng["torch"])
        if self.draws is not self.replay and "torch_device" in rng:
            self.draws.set_state(rng["torch_device"])


# --------------------------------------------------------------------- a round's batches
def _collect_round(batches: Iterator, publish: Callable[[], None], trackers: list[_RoundTracker], rbs: list,
                   stack: AgentStack, update, cfg: TrainConfig, states: list[TrainingState],
                   active: list[bool]) -> list[dict[str, float]]:
    """One round's batches: each agent stores its valid frames and does its updates (then
    ``publish``, ``training.stage.weight_publisher``); its mean losses."""
    a, n, E = cfg.agent, stack.n_agents, cfg.env.num_envs
    names = stack.loss_names
    sums = torch.zeros(len(names), n)  # each agent's running sums, as a separate run's start at 0.0
    counts = torch.zeros(len(names), n, dtype=torch.long)  # the updates that computed each loss (TD3's delay)
    for _ in range(cfg.env.episode_steps // a.collect_steps):
        batch = next(batches, None)
        if batch is None:
            raise RuntimeError("the collector ran out of frames before the stage's budget")
        n_up = []
        for i in range(n):
            part = batch[i * E:(i + 1) * E]
            valid = trackers[i].add(part)
            frames = 0
            if active[i]:  # an agent sitting the round out stores nothing
                stored = part[valid].select(*stack.in_keys)
                rbs[i].extend(stored)
                frames = stored.numel()
            states[i].frames += frames
            n_up.append(int(round(a.utd * frames)) if len(rbs[i]) >= a.batch_size else 0)
            stack.agents[i].noise.step(frames)
        for losses, ran in agents_replay_updates(rbs, update, n_up, a.batch_size, stack.in_keys,
                                                 blocks=stack.fast_path, device=stack.device):
            stacked = torch.stack(losses).to(sums.device)  # (names, N)
            ran = ran.to(sums.device)
            sums = torch.where(ran, sums + stacked, sums)
            counts += ran
        for i in range(n):
            states[i].updates += n_up[i]
        publish()
    out = []
    for i in range(n):
        out.append({name: float(sums[j, i]) / int(counts[j, i]) if counts[j, i] else math.nan
                    for j, name in enumerate(names)})
    return out


def agents_replay_updates(rbs: list, update, n_updates: Sequence[int], batch_size: int, keys: tuple, *,
                          blocks: bool = True, device: torch.device | None = None,
                          ) -> Iterator[tuple[tuple[torch.Tensor, ...], torch.Tensor]]:
    """Run each agent's ``n_updates[i]`` updates on batches its own buffer draws, all agents at once.

    Yields, per stacked update, the per-agent losses and the ``(names, N)`` mask of the losses each
    agent computed (update ``k`` holds the agents with more than ``k`` updates; the others get a
    zero batch and no step; within it, a phase an agent did not run, TD3's delayed actor, is
    masked too). With ``blocks`` and every buffer on TorchRL's ``RandomSampler``, each agent draws its
    updates' indices as one block (``training.replay``), else one ``rb.sample`` per update. The
    batches are laid out on ``device`` (default: the storage's), the networks' (the buffers stay on
    the CPU, as a separate run's, so a checkpoint's replay loads anywhere).
    """
    n_max = max(n_updates, default=0)
    if n_max == 0:
        return
    n = len(rbs)
    if blocks and all(type(rb.sampler) is RandomSampler for rb in rbs):
        drawn = {i: rbs[i].sample(n_updates[i] * batch_size) for i in range(n) if n_updates[i]}
        tensors = []
        for key in keys:
            like = next(iter(drawn.values())).get(key)
            out = torch.zeros(n_max, n, batch_size, *like.shape[1:], dtype=like.dtype, device=device or like.device)
            for i, block in drawn.items():
                out[:n_updates[i], i] = block.get(key).reshape(n_updates[i], batch_size, *like.shape[1:])
            tensors.append(out)
        for k in range(n_max):
            yield update([i for i in range(n) if n_updates[i] > k], *(t[k] for t in tensors))
        return
    for k in range(n_max):
        batches = {i: rbs[i].sample(batch_size) for i in range(n) if n_updates[i] > k}
        like = next(iter(batches.values()))
        tensors = []
        for key in keys:
            ref = like.get(key)
            out = torch.zeros(n, batch_size, *ref.shape[1:], dtype=ref.dtype, device=device or ref.device)
            for i, b in batches.items():
                out[i] = b.get(key)
            tensors.append(out)
        yield update(sorted(batches), *tensors)


def _export(agent, keep, cfg: TrainConfig, action_spec, face: dict, path: Path) -> Path:
    """The agent's ``policy.pt`` behind its declared face (``training.stage._export``), from a standalone
    copy of its kept actor (a view would save every agent's)."""
    return agent.export(path, action_spec=action_spec, agent_dt=cfg.agent.dt, actor=standalone_copy(keep.actor(agent.actor)),
                        obs_loc=face["loc"], obs_scale=face["scale"], **_declared(face))
