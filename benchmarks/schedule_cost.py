"""What the author's schedule costs: one graded curriculum per configuration, scaled to the full budget.

The author's toolbox DDPG runs one env and one gradient update per agent step (issue 14, item 8:
``env.num_envs=1 agent.utd=1 agent.collect_steps=1``); the paper_text default collects 50 envs in
rounds and does 0.25 updates per frame after every 10 steps. This benchmark trains
``curriculum=graded`` at a small ``curriculum.budget_scale`` under

- ``default``: the paper_text reading (the reference, in the same process and session);
- ``schedule``: the schedule keys alone on top of paper_text;
- ``author_code``: ``reading=author_code`` (every item: also its early stops at y > 120 or y < 0,
  whose episodes are shorter, and the kept-agent rule, with its stop at 730, left off here so
  that every stage runs its budget: ``train.keep_stop_at=null``);

and scales each stage to its full budget: from the stage's ``metrics.csv`` it takes the marginal
seconds per episode after the stage's first round (which holds the one-off compile and setup),
and adds that first round's overhead once: ``estimate = overhead + rate * full_episodes``.
Writes ``results/schedule_cost.json``. ``--scale`` sets the author-schedule runs' budget;
the default schedule runs at ``--default-scale`` (it needs several rounds of 50 episodes a stage).
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, machine_info, setup, write_results
from hydra import compose, initialize_config_dir

# This checkout's package and conf/, not the one the venv's editable install points at (a worktree
# shares the lead's venv): `python benchmarks/schedule_cost.py` puts only benchmarks/ on the path.
sys.path.insert(0, str(ROOT))

from valve_torchrl.config import CONF_DIR  # noqa: E402
from valve_torchrl.entry import train_plan  # noqa: E402
from valve_torchrl.training.curriculum import run_training  # noqa: E402

CONFIGS = {
    "default": [],
    "schedule": ["env.num_envs=1", "agent.utd=1", "agent.collect_steps=1"],
    "author_code": ["reading=author_code", "train.keep_stop_at=null"],
}
FULL = {"I_1": 930, "I_2": 2000, "II": 1000, "III": 1000, "IV": 1000, "V": 500, "VI": 2000}


def stage_estimate(metrics: Path, full_episodes: int, round_size: int) -> dict:
    """Marginal s/episode after the first round, and the stage's time at ``full_episodes``."""
    with metrics.open(newline="") as fh:
        wall = [float(r["wall_s"]) for r in csv.DictReader(fh)]
    n = len(wall)
    first = min(round_size, n)
    if n <= first:
        raise SystemExit(f"{metrics}: one round only ({n} episodes); raise the scale")
    rate = (wall[-1] - wall[first - 1]) / (n - first)
    overhead = wall[first - 1] - first * rate
    return {"episodes": n, "wall_s": wall[-1], "s_per_episode": rate, "overhead_s": overhead,
            "full_episodes": full_episodes, "full_estimate_s": overhead + rate * full_episodes}


def main() -> dict:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", type=float, default=0.01, help="budget_scale of the one-env runs")
    parser.add_argument("--default-scale", type=float, default=0.2, help="budget_scale of the default run")
    parser.add_argument("--configs", default="default,schedule,author_code")
    args, extra = parser.parse_known_args()
    setup()
    results = {"machine_before": machine_info(), "configs": {}}
    for name in args.configs.split(","):
        scale = args.default_scale if name == "default" else args.scale
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            plan = train_plan(compose("train", ["curriculum=graded", f"curriculum.budget_scale={scale}",
                                                "train.progress=false", "logger=none", *CONFIGS[name], *extra]))
        round_size = plan.cfg.env.num_envs
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            summary = run_training(plan, tmp)
            wall = time.perf_counter() - t0
            stages = [{"stage": s["stage"], "frames": s["frames"], "updates": s["updates"],
                       **stage_estimate(Path(tmp) / "stages" / s["stage"] / "metrics.csv", FULL[s["grade"]], round_size)}
                      for s in summary["stages"]]
        total = sum(s["full_estimate_s"] for s in stages)
        frames = sum(s["frames"] for s in stages)
        results["configs"][name] = {"overrides": CONFIGS[name], "scale": scale, "wall_s": wall, "stages": stages,
                                    "frames": frames, "updates": sum(s["updates"] for s in stages),
                                    "full_estimate_s": total}
        print(f"{name:12s} scale {scale:g}: {sum(s['episodes'] for s in stages)} episodes, {frames} frames in "
              f"{wall:.1f} s; full budget (8430 episodes) estimated {total:.0f} s = {total / 3600:.2f} h")
        for s in stages:
            print(f"    {s['stage']:8s} {s['episodes']:5d} ep  {1000 * s['s_per_episode'] / 150:6.2f} ms/step-slot  "
                  f"{s['s_per_episode']:6.3f} s/ep  -> {s['full_estimate_s']:8.0f} s at {s['full_episodes']}")
    results["machine_after"] = machine_info()
    if "default" in results["configs"]:
        ref = results["configs"]["default"]["full_estimate_s"]
        for name, r in results["configs"].items():
            r["ratio_to_default"] = r["full_estimate_s"] / ref
            print(f"{name:12s} {r['full_estimate_s'] / ref:6.1f}x the default schedule")
    write_results("schedule_cost", results)
    return results


if __name__ == "__main__":
    main()
