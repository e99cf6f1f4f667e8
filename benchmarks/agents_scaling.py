"""N agents in one process (``train.agents=N``): how the work per agent scales with N.

For each N (default 1, 2, 4, 8, 16, 32), in a fresh subprocess (so its peak RSS is its own):

- **agent-updates/s** of the stacked update (``agents.stacking.make_agents_update``, batch 64 per
  agent, the paper's networks, compiled as ``agent.compile`` does), N updates per call, for both
  ``train.agents_matmul`` modes; the reference is today's single-agent update
  (``agents.builder.make_update``), timed interleaved with them in the same subprocess (15
  rounds, the median of each), so each N's ratio to it is a same-run ratio;
- **agent env-frames/s** and **agent-updates/s of training**: frames and updates of every agent
  over the wall time of a graded curriculum at ``--scale`` (0.1: 843 episodes per agent), run
  through ``run_training`` as the train app runs it;
- the **wall time** of that curriculum, and the subprocess's **peak RSS** (``ru_maxrss``: the
  networks, N replay buffers of ``agent.buffer_size`` included, the env, torch itself).

``--algo td3`` (any stackable ``algo=``) measures that algorithm instead of the paper's DDPG: its
stacked and single updates (TD3: the critic phase every update, the actor phase every second,
so an agent-update is one update of either kind, as in training) and its curriculum; the results
then go to ``results/agents_scaling_<algo>.json``.

Targets (issue 17, 2 cores): at N = 8 at least 5x the N = 1 agent-updates/s; at N = 32 peak RSS
<= 4 GB; 5 agents' full graded curriculum in <= 2x one agent's (run ``--scale 1 --agents 1 5``).
Writes ``results/agents_scaling.json`` (``--scale`` other than 0.1: ``agents_scaling_scale<s>``;
``--matmul batched``: with ``_batched`` appended, so the two curricula's files sit side by side).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

from _common import ROOT, setup, verdict, write_results

BATCH = 64


def _batch(lead: tuple) -> list:
    """A batch of the update's in_keys (DDPG_KEYS), ``(*lead, BATCH, ...)``."""
    import torch

    g = torch.Generator().manual_seed(0)
    return [torch.randn(*lead, BATCH, 3, generator=g), torch.rand(*lead, BATCH, 1, generator=g) * 2 - 1,
            torch.randn(*lead, BATCH, 3, generator=g), torch.randn(*lead, BATCH, 1, generator=g),
            torch.zeros(*lead, BATCH, 1, dtype=torch.bool), torch.zeros(*lead, BATCH, 1, dtype=torch.bool)]


def _update_call(n: int, matmul: str | None, compile: bool, algo: str = "ddpg"):
    """``(call, agent-updates per call)``: ``matmul`` None is the single agent's own update (the reference)."""
    import torch

    from valve_torchrl.agents.builder import make_agent, make_update
    from valve_torchrl.agents.stacking import make_agents_update, stack_agents
    from valve_torchrl.config import AgentConfig, ExplorationConfig
    from valve_torchrl.config.schemas import ALGO_SCHEMAS
    from valve_torchrl.envs.valve_env import ValveEnv

    spec = ValveEnv(batch_size=[1]).action_spec_unbatched
    n = 1 if matmul is None else n
    agents, streams = [], []
    for i in range(n):
        torch.manual_seed(i)
        agents.append(make_agent(AgentConfig(), ExplorationConfig(), spec, algo=ALGO_SCHEMAS[algo]()))
        streams.append(torch.Generator().manual_seed(i))  # TD3's smoothing noise: each agent's own stream
    batch = _batch((n,) if matmul else ())
    if matmul is None:
        update = make_update(agents[0], 1.0, compile)
        call = lambda: update(*batch)  # noqa: E731
    else:
        stacked = make_agents_update(stack_agents(agents, matmul), [1.0] * n, compile, streams)
        call = lambda: stacked(None, *batch)  # noqa: E731
    for _ in range(20):  # compile and warm up
        call()
    return call, n


def _updates_per_s(calls: dict, seconds: float, rounds: int = 15) -> dict[str, float]:
    """Agent-updates/s of each ``(call, per_call)``, timed interleaved: ``rounds`` rounds in which
    each call runs for ``seconds / rounds`` in turn; the median round per call. Interleaving
    gives each its share of a load that changes under the run (the machine is shared)."""
    rates: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(rounds):
        for name, (call, per_call) in calls.items():
            done, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds / rounds:
                for _ in range(10):
                    call()
                done += 10
            rates[name].append(done * per_call / (time.perf_counter() - t0))
    return {name: statistics.median(r) for name, r in rates.items()}


def one(n: int, mode: str, scale: float, matmul: str, compile: bool, seconds: float, algo: str = "ddpg") -> dict:
    """What is measured for ``n`` agents in ``mode`` (this process: ``--one N --mode M``).

    One stacking mode a process: Dynamo caches the stacked update's graph by its code object and,
    with the update's tensor-only guards, a second stack of the same shapes in the same process
    would run the first one's graph (a ``per_agent`` graph timed as ``batched``)."""
    from hydra import compose, initialize_config_dir

    from valve_torchrl.config import CONF_DIR
    from valve_torchrl.entry import train_plan
    from valve_torchrl.training.agents import run_agents
    from valve_torchrl.training.curriculum import run_training

    setup(1)  # as training runs (threads: 1): two OpenMP threads on a shared machine spin-wait
    out = {"n_agents": n, "algo": algo}
    # The single agent's update is the reference of every N, timed interleaved with the stacks
    calls = {"single": _update_call(1, None, compile, algo), mode: _update_call(n, mode, compile, algo)}
    out["updates_per_s"] = _updates_per_s(calls, 2 * seconds)
    out["ratio_to_single"] = {mode: out["updates_per_s"][mode] / out["updates_per_s"]["single"]}
    out["load_average"] = list(os.getloadavg())
    if scale > 0 and mode == matmul:
        over = ["curriculum=graded", f"curriculum.budget_scale={scale}", "seed=0", "train.progress=false",
                "logger=none", f"train.agents={n}", f"train.agents_matmul={matmul}", f"agent.compile={compile}",
                f"algo={algo}"]
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            plan = train_plan(compose("train", over))
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            summary = (run_agents if plan.agents else run_training)(plan, tmp)
            wall = time.perf_counter() - t0
        runs = summary["agents"] if n > 1 else [summary]
        frames = sum(s["frames"] for r in runs for s in r["stages"])
        updates = sum(s["updates"] for r in runs for s in r["stages"])
        out.update(curriculum_wall_s=wall, frames=frames, updates=updates, env_frames_per_s=frames / wall,
                   train_updates_per_s=updates / wall)
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    # A LazyTensorStorage allocates its whole capacity at the first write, but only the pages
    # written count in the RSS: a short run touches little of it. The full buffers' size, from
    # the bytes of one stored transition (the update's in_keys), bounds what a long run adds.
    from valve_torchrl.config import AgentConfig

    per_transition = sum(t[0].numel() * t.element_size() for t in _batch(()))
    out["replay_full_mb"] = n * AgentConfig().buffer_size * per_transition / 2**20
    out["peak_rss_full_replay_bound_mb"] = out["peak_rss_mb"] + out["replay_full_mb"]
    return out


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[1, 2, 4, 8, 16, 32])
    parser.add_argument("--scale", type=float, default=0.1, help="curriculum.budget_scale (0: no curriculum)")
    parser.add_argument("--curriculum-agents", type=int, nargs="*", default=None,
                        help="the N that also run the curriculum (default: every N of --agents)")
    parser.add_argument("--matmul", default="per_agent", help="train.agents_matmul of the curriculum")
    parser.add_argument("--no-compile", dest="compile", action="store_false")
    parser.add_argument("--algo", default="ddpg", help="algo= of the agents (ddpg | td3)")
    parser.add_argument("--seconds", type=float, default=3.0, help="timing of each update measurement")
    parser.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--mode", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one is not None:
        print(json.dumps(one(args.one, args.mode, args.scale, args.matmul, args.compile, args.seconds, args.algo)))
        return {}
    load_before = os.getloadavg()
    rows = []
    for n in args.agents:
        scale = args.scale if args.curriculum_agents is None or n in args.curriculum_agents else 0
        row = {"n_agents": n, "updates_per_s": {}, "ratio_to_single": {}, "single_per_mode": {}}
        for mode in (args.matmul, *(m for m in ("per_agent", "batched") if m != args.matmul)):
            cmd = [sys.executable, __file__, "--one", str(n), "--mode", mode, "--scale", str(scale),
                   "--matmul", args.matmul, "--seconds", str(args.seconds), "--algo", args.algo,
                   *([] if args.compile else ["--no-compile"])]
            env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
            done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
            if done.returncode:
                sys.exit(f"N = {n} ({mode}) failed:\n{done.stderr[-3000:]}")
            got = json.loads(done.stdout.strip().splitlines()[-1])
            print(json.dumps(got), flush=True)
            row["updates_per_s"][mode] = got["updates_per_s"][mode]
            row["ratio_to_single"][mode] = got["ratio_to_single"][mode]
            row["single_per_mode"][mode] = got["updates_per_s"]["single"]
            row.setdefault("load_average", {})[mode] = got["load_average"]
            if mode == args.matmul:  # the curriculum and the memory: this mode's process
                row.update({k: v for k, v in got.items() if k not in ("n_agents", "updates_per_s", "ratio_to_single",
                                                                       "load_average")})
                row["updates_per_s"]["single"] = got["updates_per_s"]["single"]
        rows.append(row)
    print(f"\n{'N':>3s} {'upd/s single':>12s} {'upd/s per_agent':>15s} {'(x single)':>10s} {'upd/s batched':>13s} "
          f"{'(x single)':>10s} {'train upd/s':>11s} {'frames/s':>9s} {'curric. s':>9s} {'RSS MB':>7s}")
    for r in rows:
        u, x = r["updates_per_s"], r["ratio_to_single"]
        print(f"{r['n_agents']:3d} {u['single']:12.0f} {u['per_agent']:15.0f} {x['per_agent']:10.2f} "
              f"{u['batched']:13.0f} {x['batched']:10.2f} "
              f"{r.get('train_updates_per_s', float('nan')):11.0f} {r.get('env_frames_per_s', float('nan')):9.0f} "
              f"{r.get('curriculum_wall_s', float('nan')):9.1f} {r['peak_rss_mb']:7.0f} "
              f"{r['peak_rss_full_replay_bound_mb']:10.0f}")
    by_n = {r["n_agents"]: r for r in rows}
    verdicts = {}
    if 8 in by_n:  # against the single agent's update timed interleaved in the same process
        for mode in ("per_agent", "batched"):
            ratio = by_n[8]["ratio_to_single"][mode]
            verdicts[f"n8_updates_{mode}"] = {"ratio": ratio, "target": 5.0, "verdict": verdict(ratio, 5.0, True)}
    if 32 in by_n:
        rss = by_n[32]["peak_rss_full_replay_bound_mb"] / 1024  # the bound: full replay buffers
        verdicts["n32_peak_rss_gb"] = {"value": rss, "target": 4.0, "verdict": verdict(rss, 4.0, False)}
    if 1 in by_n and 5 in by_n and "curriculum_wall_s" in by_n[1]:
        ratio = by_n[5]["curriculum_wall_s"] / by_n[1]["curriculum_wall_s"]
        verdicts["n5_curriculum_ratio"] = {"ratio": ratio, "target": 2.0, "verdict": verdict(ratio, 2.0, False)}
    for name, v in verdicts.items():
        print(f"{name}: {v.get('ratio', v.get('value')):.2f} (target {v['target']}): {v['verdict']}")
    results = {"algo": args.algo, "scale": args.scale, "matmul": args.matmul, "compile": args.compile, "batch": BATCH,
               "load_average_before": list(load_before), "rows": rows, "verdicts": verdicts}
    name = "agents_scaling" if args.scale == 0.1 else f"agents_scaling_scale{args.scale:g}"
    if args.algo != "ddpg":
        name = name.replace("agents_scaling", f"agents_scaling_{args.algo}")
    if args.matmul != "per_agent":  # the curriculum's mode: a batched run must not overwrite the default's file
        name += f"_{args.matmul}"
    print("wrote", write_results(name, results))
    return results


if __name__ == "__main__":
    main()
