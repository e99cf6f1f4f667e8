"""Calibrating ``reward.travel_budget``: what the PI front's ~500 % PI spends per training step.

Issue 15's goal is a valve travel of at most 500 % over Expt-2 (2,000 s of the benchmark waveform),
but the budget of ``reward.travel_budget`` is in % per agent step of *training* episodes (150 s at
grade VI from a random step, ``ValveEnv``'s reset), a different load on the valve: a training
episode is one step of up to 80 flow units, Expt-2 is ten steps of 10-50 in 2,000 s. This measures
the exchange rate with the project's own pieces, not a formula:

1. The Expt-2 PI front, as the frontier app computes it (``frontier_evaluation.evaluate_gains`` on
   the default ``frontier.grid`` of ``conf/frontier.yaml``, ``experiment=expt2_benchmark``, its
   noise and seed; ``analysis.frontier.non_dominated`` on (IAE, valve travel)).
2. Its members whose Expt-2 travel lies within ``--band`` of 500 % (default 400-625 %).
3. Each of them on ``--episodes`` training episodes of grade VI: the reference and the initial flow
   drawn as ``ValveEnv`` draws them (``plant.signals.random_levels`` from a seeded generator,
   reference first), the loop at rest at the initial flow, 150 s, no noise (``conf/train.yaml``'s
   ``noise: none``), through the evaluation engine (``simulation.simulate``, the PI run every
   simulator step as on the front); its valve travel (``plant.metrics``, SPEC section 3) / 150
   agent steps.
4. The per-step travel at 500 % on Expt-2, interpolated linearly in Expt-2 travel between the two
   members that bracket 500 % (the front is monotone in travel).

Run: ``.venv/bin/python benchmarks/travel_calibration.py`` (about 25 s of CPU, 50 s on the busy
2 cores: the 1,024-member front is a third of it); writes ``benchmarks/results/travel_calibration.json``. It is a
measurement of the plant under PI control, not of speed: nothing here is timed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import setup, write_results  # noqa: E402

from valve_torchrl.analysis.frontier import non_dominated  # noqa: E402
from valve_torchrl.config import CONF_DIR, EnvConfig  # noqa: E402
from valve_torchrl.controllers.pid import PID  # noqa: E402
from valve_torchrl.frontier_evaluation import evaluate_gains, member_gains, members  # noqa: E402
from valve_torchrl.plant.signals import Disturbances, Waveform, random_levels  # noqa: E402
from valve_torchrl.simulation import make_plant, simulate  # noqa: E402

GOAL_TRAVEL = 500.0  # %, issue 15's Expt-2 travel


def expt2_front():
    """The frontier app's typed config for Expt-2 and its PI front: ``(cfg, gains, metrics, front_idx)``."""
    from hydra import compose, initialize_config_dir

    from valve_torchrl.entry import to_typed

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        plan = to_typed("frontier", compose(config_name="frontier", overrides=["experiment=expt2_benchmark"]))
    cfg = plan.cfg
    gains = member_gains(cfg.frontier.family, members(cfg.frontier, cfg.seed), None)
    metrics = evaluate_gains(cfg, gains["Kp"], gains["Ki"], gains["Kd"])
    return cfg, gains, metrics, non_dominated(metrics["iae"], metrics["valve_travel"])


def training_travel_per_step(cfg, Kp: np.ndarray, Ki: np.ndarray, episodes: int, seed: int,
                             episode_s: float = 150.0, agent_dt: float = 1.0) -> np.ndarray:
    """Valve travel per agent step (%) of PI members on training episodes, ``(members, episodes)``.

    The episodes are ``ValveEnv``'s reset draws (``env.reference_base``, ``env.reference_high`` of
    ``EnvConfig``), on ``cfg``'s plant and valve (grade VI: the nominal ones), without noise.
    """
    env = EnvConfig()
    g = torch.Generator().manual_seed(seed)
    kw = dict(base=env.reference_base, high=env.reference_high, device="cpu")
    refs, y0s = random_levels(g, episodes, **kw), random_levels(g, episodes, **kw)  # ValveEnv's order
    h, B = cfg.sim.dt, len(Kp)
    out = np.zeros((B, episodes))
    for j in range(episodes):
        pid = PID(np.asarray(Kp, float), np.asarray(Ki, float), np.zeros(B), cfg.frontier.N, h, False, True, 0.0, 100.0)
        res = simulate(make_plant(cfg.plant, cfg.valve, h, batch=B), pid, Waveform.constant(float(refs[j])),
                       Disturbances(), h=h, duration=episode_s, seed=seed, y0=float(y0s[j]), trace=False)
        out[:, j] = res.metrics["valve_travel"] / (episode_s / agent_dt)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=200, help="training episodes drawn (default 200)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--band", type=float, nargs=2, default=[400.0, 625.0], help="Expt-2 travel band, %%")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    setup(args.threads)

    cfg, gains, m, front = expt2_front()
    lo, hi = args.band
    picked = [int(i) for i in front if lo <= m["valve_travel"][i] <= hi]
    Kp, Ki = gains["Kp"][picked], gains["Ki"][picked]
    per_step = training_travel_per_step(cfg, Kp, Ki, args.episodes, args.seed)
    rows = []
    for k, i in enumerate(picked):
        rows.append({"Kp": float(gains["Kp"][i]), "Ki": float(gains["Ki"][i]), "expt2_iae": float(m["iae"][i]),
                     "expt2_travel_pct": float(m["valve_travel"][i]),
                     "expt2_travel_per_step": float(m["valve_travel"][i]) / cfg.sim.duration,
                     "train_travel_per_step_mean": float(per_step[k].mean()),
                     "train_travel_per_step_median": float(np.median(per_step[k])),
                     "train_travel_per_step_p90": float(np.quantile(per_step[k], 0.9))})
    rows.sort(key=lambda r: r["expt2_travel_pct"])
    below = [r for r in rows if r["expt2_travel_pct"] <= GOAL_TRAVEL]
    above = [r for r in rows if r["expt2_travel_pct"] > GOAL_TRAVEL]
    at_goal = None
    if below and above:
        a, b = below[-1], above[0]
        w = (GOAL_TRAVEL - a["expt2_travel_pct"]) / (b["expt2_travel_pct"] - a["expt2_travel_pct"])
        at_goal = {key: a[key] + w * (b[key] - a[key]) for key in ("train_travel_per_step_mean",
                                                                   "train_travel_per_step_median")}
    print(f"Expt-2 PI front members with travel in [{lo:g}, {hi:g}] %, on {args.episodes} training episodes of grade VI:")
    print(f"{'Kp':>8} {'Ki':>10} {'IAE':>8} {'travel %':>9} {'%/s Expt-2':>10} {'%/step train mean':>18} "
          f"{'median':>7} {'p90':>7}")
    for r in rows:
        print(f"{r['Kp']:8.4f} {r['Ki']:10.3g} {r['expt2_iae']:8.0f} {r['expt2_travel_pct']:9.1f} "
              f"{r['expt2_travel_per_step']:10.3f} {r['train_travel_per_step_mean']:18.3f} "
              f"{r['train_travel_per_step_median']:7.3f} {r['train_travel_per_step_p90']:7.3f}")
    if at_goal is not None:
        print(f"at {GOAL_TRAVEL:g} % on Expt-2 (interpolated): {at_goal['train_travel_per_step_mean']:.3f} %/step "
              f"(mean over episodes), {at_goal['train_travel_per_step_median']:.3f} (median)")
    write_results("travel_calibration", {
        "what": "valve travel per agent step on grade-VI training episodes of the Expt-2 PI front's members near "
                f"{GOAL_TRAVEL:g} % Expt-2 travel",
        "episodes": args.episodes, "seed": args.seed, "band_pct": [lo, hi], "front_size": int(len(front)),
        "members": rows, "at_goal": at_goal})


if __name__ == "__main__":
    main()
