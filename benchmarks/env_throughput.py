"""Agent steps per second of ``ValveEnv`` against the engine it runs on and a raw torch kernel.

SPEC section 6: env throughput at batch 1024, h = 0.1 s (10 plant steps per agent step), target
>= 1e6 agent steps/s, with TorchRL's overhead <= 1.5x a raw torch plant kernel.

Measured, in one run, at B = 1, 64 and 1024 on the nominal plant (L = 2.5 s, fS = 8.4, fD = 3.524),
with uniform random actions in [-1, 1] (the valve slips at most agent steps):

- ``env.step``: a loop of ``td = env.step(td.set("action", a))["next"]`` over pre-drawn actions
  (no resets: episodes simply run on past 150 steps);
- ``env.rollout``: ``env.rollout(n, RandomPolicy(action_spec), break_when_any_done=False)``, with
  TorchRL's auto-reset every 150 steps (and on out-of-range flows) and the stacking of the output;
- ``engine``: ``LoopEngine.run(..., record=False)`` with a held command (``HeldCommand``), one
  call per agent step of 10 plant steps, exactly as the env drives it, without TorchRL. It takes
  each sample period whole (one matrix product, ``LoopEngine._period_step``), so it is faster
  than the step-by-step kernel, and ``env/engine`` is what TorchRL and the env's bookkeeping add;
- ``kernel``: a plain eager torch loop written here from SPEC section 1 (stiction valve, then the
  exact fractional-delay FOPTD update, one simulator step at a time, batched, float64). It is
  checked against the engine to 1e-9 before it is timed. The target's "TorchRL overhead" is
  the env's time over this kernel's;
- ``kernel+obs``: the same kernel plus what the env computes on top of the plant, the error
  integral every simulator step and the hybrid reward with its range check every agent step
  (for information: how much of the env/kernel ratio is observation work rather than TorchRL);
- at B = 1024 only, ``env.step`` again for every other observation kind (``obs=prev_command``,
  ``valve_position``, ``history`` at its default k = 4) and action map (``action=incremental``,
  ``residual_pi``), the heaviest pair together (``history+residual_pi``), and with the wear
  costs on (``wear``: all three weights set; without input noise the env counts them from the
  sample instant's command and position, ``ValveEnv._wear_costs``), each against
  the same kernel in the same interleaved repeats (issue 15: within 1.5x the kernel).

Run: ``.venv/bin/python benchmarks/env_throughput.py`` (or ``make bench``); writes
``benchmarks/results/env_throughput.json``. ``--threads 1`` times at one torch thread (as training
runs): on a loaded machine the engine's per-period matrix product spin-waits at two threads (we
saw it 8x slower at a load average of 9 on 2 cores), which says nothing of the env.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import interleaved_times, setup, verdict, write_results  # noqa: E402

from valve_torchrl.config import ActionConfig, ObsConfig, PlantConfig, RewardConfig  # noqa: E402
from valve_torchrl.controllers.base import HeldCommand  # noqa: E402
from valve_torchrl.controllers.policy_io import policy_io  # noqa: E402
from valve_torchrl.envs import ValveEnv, action_to_command  # noqa: E402
from valve_torchrl.plant.loop import LoopEngine, Plant  # noqa: E402
from valve_torchrl.plant.signals import random_levels  # noqa: E402

K, T, L, FS, FD = 3.8163, 156.46, 2.5, 8.4, 3.524
H, AGENT_DT = 0.1, 1.0
SUB = round(AGENT_DT / H)
BATCHES = (1, 64, 1024)
STEPS = {1: 1500, 64: 1000, 1024: 300}  # agent steps per timed call
REPEATS = 7  # interleaved: each repeat runs every variant once
TARGET_STEPS_S = 1e6  # at B = 1024
TARGET_OVERHEAD = 1.5  # env time / raw kernel time, at B = 1024


def draw_actions(n: int, B: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return 2.0 * torch.rand(n, B, 1, generator=g) - 1.0


# ----------------------------------------------------------------------------- raw kernel
class RawKernel:
    """SPEC section 1 per simulator step, batched float64, eager torch; no chunking, no TorchRL.

    ``L = m h + d``, ``a = e^{-h/T}``:
    ``y[n+1] = a y[n] + k(1 - e^{-(h-d)/T}) x[n-m] + k(e^{-(h-d)/T} - a) x[n-m-1]``, where ``x[n]``
    is the stiction valve's position after command ``u[n]``; the delay line is a ring of m + 2.
    """

    def __init__(self, B: int):
        self.m = int(math.floor(L / H + 1e-9))
        d = L - self.m * H
        d = 0.0 if d < 1e-9 * H else d
        self.a = math.exp(-H / T)
        self.b0 = K * (1.0 - math.exp(-(H - d) / T))
        self.b1 = K * (math.exp(-(H - d) / T) - self.a)
        self.D = self.m + 2
        self.B = B

    def reset(self, y0: torch.Tensor) -> None:
        self.y = y0.clone()
        self.x = y0 / K
        self.hist = self.x[:, None].expand(-1, self.D).clone()
        self.ie = torch.zeros_like(y0)
        self.p = 0  # ring slot of the next x[n]

    def agent_step(self, u: torch.Tensor, record: list | None = None) -> None:
        """Hold command ``u`` (``(B,)``, %, already in [0, 100]) for ``SUB`` simulator steps."""
        m, D, hist = self.m, self.D, self.hist
        x, y = self.x, self.y
        for _ in range(SUB):
            if record is not None:
                record.append(y)
            e = u - x
            x = torch.where(e.abs() > FS, u - FD * torch.sign(e), x).clamp_(0.0, 100.0)
            hist[:, self.p] = x
            y = self.a * y + self.b0 * hist[:, (self.p - m) % D] + self.b1 * hist[:, (self.p - m - 1) % D]
            self.p = (self.p + 1) % D
        self.x, self.y = x, y

    def agent_step_obs(self, u: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        """``agent_step`` plus the observation's error integral and the hybrid reward."""
        m, D, hist = self.m, self.D, self.hist
        x, y, ie = self.x, self.y, self.ie
        for _ in range(SUB):
            ie = ie + H * (r - y)
            e = u - x
            x = torch.where(e.abs() > FS, u - FD * torch.sign(e), x).clamp_(0.0, 100.0)
            hist[:, self.p] = x
            y = self.a * y + self.b0 * hist[:, (self.p - m) % D] + self.b1 * hist[:, (self.p - m - 1) % D]
            self.p = (self.p + 1) % D
        self.x, self.y, self.ie = x, y, ie
        reward = 1.0 / ((r - y).abs() + 0.1)
        return torch.where((y <= 0) | (y > 200.0), -100.0, reward)


def check_kernel_against_engine() -> float:
    """Max relative difference of the kernel's flow from the engine's over 40 agent steps."""
    B, n = 8, 40
    g = torch.Generator().manual_seed(1)
    y0 = random_levels(g, B)
    u = action_to_command(draw_actions(n, B, seed=2)[..., 0].double())
    plant = Plant.build("foptd", K, T, L, FS, FD, H, B)
    cmd = HeldCommand(AGENT_DT)
    eng = LoopEngine(plant, cmd, H, max_chunk=SUB)
    eng.reset(y0, y0)
    r = torch.full((B, SUB), 60.0, dtype=torch.float64)
    ys_eng = []
    for uj in u:
        cmd.command = uj
        ys_eng.append(eng.run(r).y)
    kern = RawKernel(B)
    kern.reset(y0)
    ys_k: list = []
    for uj in u:
        kern.agent_step(uj, ys_k)
    y_eng = torch.cat(ys_eng, 1)
    y_k = torch.stack(ys_k, 1)
    return float(((y_k - y_eng).abs() / y_eng.abs()).max())


# ----------------------------------------------------------------------------- runners
def _io(obs: str = "paper", action: str = "absolute"):
    """The observation kind and action map of the YAML defaults (history k = 4; delta_max 10 %,
    SIMC tau_c 20 s)."""
    return policy_io(ObsConfig(name=obs, kind=obs, k=4 if obs == "history" else None),
                     ActionConfig(name=action, kind=action, delta_max=None if action == "absolute" else 10.0,
                                  tau_c=20.0 if action == "residual_pi" else None),
                     PlantConfig(k=K, T=T, L=L))


#: The env.step variants timed at the target batch beside the default: name -> (PolicyIO, reward).
KINDS = {
    "obs=prev_command": (_io("prev_command"), None),
    "obs=valve_position": (_io("valve_position"), None),
    "obs=history": (_io("history"), None),
    "action=incremental": (_io(action="incremental"), None),
    "action=residual_pi": (_io(action="residual_pi"), None),
    "history+residual_pi": (_io("history", "residual_pi"), None),
    "wear": (_io(), RewardConfig(travel_weight=0.01, reversal_weight=0.1, command_weight=0.01)),
}


def make_env_step(B: int, n: int, io=None, reward_cfg=None):
    env = ValveEnv(batch_size=[B], sim_dt=H, agent_dt=AGENT_DT, seed=0, io=io, reward_cfg=reward_cfg)
    actions = draw_actions(n, B)

    def run():
        td = env.reset()
        for a in actions:
            td = env.step(td.set("action", a))["next"]

    return run


def make_env_rollout(B: int, n: int):
    from torchrl.envs.utils import RandomPolicy

    env = ValveEnv(batch_size=[B], sim_dt=H, agent_dt=AGENT_DT, seed=0)
    policy = RandomPolicy(env.action_spec)
    return lambda: env.rollout(n, policy=policy, break_when_any_done=False)


def make_engine(B: int, n: int):
    plant = Plant.build("foptd", K, T, L, FS, FD, H, B)
    cmd = HeldCommand(AGENT_DT)
    eng = LoopEngine(plant, cmd, H, max_chunk=SUB)  # as ValveEnv builds it
    g = torch.Generator().manual_seed(0)
    y0, r0 = random_levels(g, B), random_levels(g, B)
    commands = action_to_command(draw_actions(n, B)[..., 0].clamp(-1, 1).double())
    r = r0[:, None].expand(B, SUB).clone()

    def run():
        eng.reset(y0, r0)
        for u in commands:
            cmd.command = u
            eng.run(r, record=False)

    return run


def make_kernel(B: int, n: int):
    kern = RawKernel(B)
    g = torch.Generator().manual_seed(0)
    y0 = random_levels(g, B)
    commands = action_to_command(draw_actions(n, B)[..., 0].clamp(-1, 1).double())

    def run():
        kern.reset(y0)
        for u in commands:
            kern.agent_step(u)

    return run


def make_kernel_obs(B: int, n: int):
    kern = RawKernel(B)
    g = torch.Generator().manual_seed(0)
    y0, r0 = random_levels(g, B), random_levels(g, B)
    commands = action_to_command(draw_actions(n, B)[..., 0].clamp(-1, 1).double())

    def run():
        kern.reset(y0)
        for u in commands:
            kern.agent_step_obs(u, r0)

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: the 2 of SPEC's machine)")
    args = parser.parse_args()
    if args.threads is None:
        setup()
    else:
        setup(args.threads)
    err = check_kernel_against_engine()
    print(f"raw kernel vs LoopEngine, 40 agent steps at B = 8: max relative flow difference {err:.2e}")
    if err > 1e-9:
        raise SystemExit("the raw kernel does not reproduce the engine; not timing it")
    print(f"load average {os.getloadavg()[0]:.2f} (1 min)")
    rows = {}
    header = f"{'B':>5} {'variant':>12} {'agent steps/s':>14} {'us/agent step':>14}"
    print(f"\nh = {H} s, agent dt = {AGENT_DT} s ({SUB} plant steps per agent step), nominal plant, "
          f"{REPEATS} interleaved repeats (median)\n{header}")
    for B in BATCHES:
        n = STEPS[B]
        row = {}
        makers = {"env.step": make_env_step, "env.rollout": make_env_rollout, "engine": make_engine,
                  "kernel": make_kernel, "kernel+obs": make_kernel_obs}
        runs = {name: make(B, n) for name, make in makers.items()}
        if B == BATCHES[-1]:
            runs.update({f"env.step[{kind}]": make_env_step(B, n, io, rc) for kind, (io, rc) in KINDS.items()})
        timings = interleaved_times(runs, REPEATS)
        for name, t in timings.items():
            per_step = t["median_s"] / n  # seconds per batched agent step
            row[name] = {"agent_steps": n, "timing": t, "batched_step_us": 1e6 * per_step,
                         "agent_steps_per_s": B / per_step}
            print(f"{B:>5} {name:>12} {B / per_step:>14.4g} {1e6 * per_step:>14.1f}")
        for name in row:
            if name.startswith("env.step["):
                row[name]["ratio_to_kernel"] = row[name]["batched_step_us"] / row["kernel"]["batched_step_us"]
                row[name]["ratio_to_default_step"] = row[name]["batched_step_us"] / row["env.step"]["batched_step_us"]
        for name in ("env.step", "env.rollout"):
            row[name]["ratio_to_engine"] = row[name]["batched_step_us"] / row["engine"]["batched_step_us"]
            row[name]["ratio_to_kernel"] = row[name]["batched_step_us"] / row["kernel"]["batched_step_us"]
            row[name]["ratio_to_kernel_obs"] = (row[name]["batched_step_us"]
                                                / row["kernel+obs"]["batched_step_us"])
        print(f"{'':>5} ratios env.step/engine {row['env.step']['ratio_to_engine']:.2f}, "
              f"env.step/kernel {row['env.step']['ratio_to_kernel']:.2f}, "
              f"env.rollout/engine {row['env.rollout']['ratio_to_engine']:.2f}, "
              f"env.rollout/kernel {row['env.rollout']['ratio_to_kernel']:.2f}")
        rows[str(B)] = row

    big = rows[str(BATCHES[-1])]
    targets = {}
    print(f"\nTargets at B = {BATCHES[-1]} (SPEC section 6; reference: raw torch kernel ~1.9e6 agent steps/s):")
    for name in ("env.step", "env.rollout"):
        sps, ratio = big[name]["agent_steps_per_s"], big[name]["ratio_to_kernel"]
        targets[name] = {
            "agent_steps_per_s": sps, "target_agent_steps_per_s": TARGET_STEPS_S,
            "meets_throughput": sps >= TARGET_STEPS_S,
            "overhead_vs_kernel": ratio, "target_overhead_vs_kernel": TARGET_OVERHEAD,
            "meets_overhead": ratio <= TARGET_OVERHEAD,
        }
        print(f"  {name:>11}: {sps:.3g} agent steps/s (target >= {TARGET_STEPS_S:.0e}: "
              f"{verdict(sps, TARGET_STEPS_S, True)}); {ratio:.2f}x the raw kernel "
              f"(target <= {TARGET_OVERHEAD}x: {verdict(ratio, TARGET_OVERHEAD, False)})")
    kinds = {}
    print(f"\nObservation kinds and action maps at B = {BATCHES[-1]} (issue 15: env.step <= {TARGET_OVERHEAD}x "
          f"the raw kernel), beside the default env.step ({big['env.step']['ratio_to_kernel']:.2f}x):")
    for name, r in big.items():
        if name.startswith("env.step["):
            kinds[name] = {"ratio_to_kernel": r["ratio_to_kernel"], "ratio_to_default_step": r["ratio_to_default_step"],
                           "meets_overhead": r["ratio_to_kernel"] <= TARGET_OVERHEAD}
            print(f"  {name:>30}: {r['batched_step_us']:7.1f} us a batched step, {r['ratio_to_kernel']:.2f}x the "
                  f"kernel ({verdict(r['ratio_to_kernel'], TARGET_OVERHEAD, False)}), "
                  f"{r['ratio_to_default_step']:.2f}x the default env.step")
    targets["kinds"] = kinds
    print(f"  raw kernel: {big['kernel']['agent_steps_per_s']:.3g} agent steps/s "
          f"(with the observation and reward: {big['kernel+obs']['agent_steps_per_s']:.3g}); "
          f"engine: {big['engine']['agent_steps_per_s']:.3g}; "
          f"env.step/kernel+obs {big['env.step']['ratio_to_kernel_obs']:.2f}")
    path = write_results("env_throughput", {
        "settings": {"sim_dt": H, "agent_dt": AGENT_DT, "plant_steps_per_agent_step": SUB,
                     "plant": {"k": K, "T": T, "L": L, "fS": FS, "fD": FD}, "batches": list(BATCHES),
                     "repeats": REPEATS, "actions": "uniform in [-1, 1]", "torch_threads": torch.get_num_threads()},
        "kernel_check_max_rel_diff": err,
        "results": rows,
        "targets": targets,
    })
    print(f"\nload average {os.getloadavg()[0]:.2f} (1 min); wrote {path}")


if __name__ == "__main__":
    main()
