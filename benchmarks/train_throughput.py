"""Gradient updates/s at batch 64 with the paper's networks, lever by lever, and frames/s in training.

In one run, on the same replay contents:

- ``plain_torchrl``: the reference, a straightforward loop over TorchRL's pieces:
  ``TensorDictReplayBuffer.sample``, eager ``DDPGLoss``, two ``Adam`` optimisers and
  ``SoftUpdate.step``;
- the levers, added one at a time: fused Adam (one optimiser, two groups), the fused soft update
  (one ``_foreach_lerp_``), sampling by direct index into the storage, ``torch.compile`` of the
  loss forward and backward (guards on tensors only), one storage index per block of updates,
  Inductor's C++ wrapper, and ``FusedAdamStep`` with ``clip_grad_norms_`` (Adam's fused kernel
  and the gradient clipping without their per-call Python bookkeeping). Since then the project
  clips with ``clip_grad_norms_`` in every variant that goes through ``_make_update``;
- ``project``: ``training.stage._make_update`` as training uses it, at the machine's 2 threads
  and at training's default of 1 (these tiny networks lose more to thread hand-offs than they
  gain), with ``plain_torchrl`` at 1 thread too, so that each figure has its reference;
- the variants are built first and then timed in turn within each repeat (medians of 7), so that
  a drifting load on a shared machine hits them alike;
- ``training``: frames/s and updates/s of ``train_stage`` on grade I.1 at UTD 1 and at the default
  UTD, at the config's torch threads (1), compile warm.

Target (SPEC section 6): >= 1000 updates/s on 2 cores; references on this machine class:
Stable-Baselines3 DDPG about 450/s, a plain TorchRL DDPGLoss loop about 375/s.
"""

from __future__ import annotations

import contextlib
import tempfile
import time

import torch
from _common import interleaved_times, setup, verdict, write_results
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.objectives import SoftUpdate

from valve_torchrl.agents.ddpg import FusedAdamStep, make_actor, make_critic, make_loss
from valve_torchrl.config import GradeConfig, TrainConfig
from valve_torchrl.envs.valve_env import ValveEnv
from valve_torchrl.training.stage import (
    _LOSS_KEYS,
    StageSpec,
    _make_update,
    _sample_blocks,
    train_stage,
)

N_UPDATES = 1000
REPEATS = 7  # interleaved: each repeat runs every variant once
BATCH = 64


def _replay(n: int = 50_000) -> TensorDictReplayBuffer:
    g = torch.Generator().manual_seed(0)
    data = TensorDict({
        "observation": torch.randn(n, 3, generator=g), "action": torch.rand(n, 1, generator=g) * 2 - 1,
        ("next", "observation"): torch.randn(n, 3, generator=g), ("next", "reward"): torch.rand(n, 1, generator=g),
        ("next", "done"): torch.zeros(n, 1, dtype=torch.bool), ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
    }, [n])
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(n), batch_size=BATCH)
    rb.extend(data)
    return rb


def _nets():
    torch.manual_seed(0)
    spec = ValveEnv(batch_size=[1]).action_spec_unbatched
    actor, critic = make_actor(spec, [3], "tanh"), make_critic([50, 25], 25)
    loss, fused_soft = make_loss(actor, critic, 0.9, 1e-3)
    ap = list(loss.actor_network_params.values(True, True))
    cp = list(loss.value_network_params.values(True, True))
    return loss, fused_soft, ap, cp


def _plain_loop(rb):
    """Everything as TorchRL's examples write it."""
    loss, _, ap, cp = _nets()
    soft = SoftUpdate(loss, tau=1e-3)
    oa, oc = torch.optim.Adam(ap, lr=1e-4), torch.optim.Adam(cp, lr=1e-3)

    def step():
        out = loss(rb.sample())
        (out["loss_actor"] + out["loss_value"]).backward()
        torch.nn.utils.clip_grad_norm_(ap, 1.0)
        torch.nn.utils.clip_grad_norm_(cp, 1.0)
        oa.step(), oc.step(), oa.zero_grad(), oc.zero_grad()
        soft.step()

    return step


def _lever_loop(rb, *, fused_adam: bool, fused_soft: bool, direct: bool, compile: bool, block: bool = False,
                cpp_wrapper: bool = False, short_adam: bool = False):
    loss, fsoft, ap, cp = _nets()
    soft = fsoft if fused_soft else SoftUpdate(loss, tau=1e-3)
    if fused_adam:
        optim = torch.optim.Adam([{"params": ap, "lr": 1e-4}, {"params": cp, "lr": 1e-3}], fused=True)
        optim = FusedAdamStep(optim) if short_adam else optim
    else:
        optim = _TwoAdam(ap, cp)
    update = _make_update(loss, optim, soft, ap, cp, 1.0, compile, cpp_wrapper=cpp_wrapper)

    def sample():
        td = rb.storage[torch.randint(len(rb), (BATCH,))] if direct else rb.sample()
        return tuple(td.get(k) for k in _LOSS_KEYS)

    if block:  # as training does: one storage index for a block of updates, then views
        state = {"it": iter(())}

        def step():
            try:
                tensors = next(state["it"])
            except StopIteration:
                state["it"] = _sample_blocks(rb, 125, BATCH)
                tensors = next(state["it"])
            update(*tensors)

        return step
    return lambda: update(*sample())


class _TwoAdam:
    """Two plain Adam optimisers behind one ``step``/``zero_grad`` (the lever's baseline)."""

    def __init__(self, ap, cp):
        self.opts = (torch.optim.Adam(ap, lr=1e-4), torch.optim.Adam(cp, lr=1e-3))

    def step(self):
        for o in self.opts:
            o.step()

    def zero_grad(self, set_to_none=True):
        for o in self.opts:
            o.zero_grad(set_to_none=set_to_none)


@contextlib.contextmanager
def _torch_threads(threads: int):
    """Torch at ``threads`` threads inside the block, restored afterwards."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _at_threads(step, threads: int):
    """The same update with torch at ``threads`` threads."""

    def run():
        with _torch_threads(threads):
            step()

    return run


def _rates(steps: dict, n: int = N_UPDATES, repeats: int = REPEATS) -> dict:
    """Updates/s of each variant, ``n`` updates per timed call, the variants interleaved."""
    times = interleaved_times({name: (lambda s=s: [s() for _ in range(n)]) for name, s in steps.items()}, repeats)
    return {name: {"updates_per_s": n / t["median_s"], "ms_per_update": 1e3 * t["median_s"] / n, "timing": t}
            for name, t in times.items()}


def _training(utd: float, episodes: int = 100) -> dict:
    cfg = TrainConfig()
    cfg.agent.utd = utd
    cfg.train.progress = False
    cfg.logger.kind = "none"
    cfg.train.validate_every = 10_000
    grade = GradeConfig(name="I_1", L=0.1, friction=0.1, episodes=episodes)
    spec = StageSpec("bench", grade, episodes, L=0.1, f_s=0.84, f_d=0.3524)
    # At the config's threads, as run_training sets them (1 by default).
    with _torch_threads(cfg.threads or torch.get_num_threads()), tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = train_stage(cfg, spec, d)
        wall = time.perf_counter() - t0
    return {"utd": utd, "threads": cfg.threads, "episodes": res.episodes, "frames": res.frames, "updates": res.updates, "wall_s": wall,
            "frames_per_s": res.frames / wall, "updates_per_s": res.updates / wall}


def main() -> dict:
    setup()
    rb = _replay()
    levers = [
        ("project structure, no levers", dict(fused_adam=False, fused_soft=False, direct=False, compile=False)),
        ("+ fused Adam", dict(fused_adam=True, fused_soft=False, direct=False, compile=False)),
        ("+ fused soft update", dict(fused_adam=True, fused_soft=True, direct=False, compile=False)),
        ("+ direct storage index", dict(fused_adam=True, fused_soft=True, direct=True, compile=False)),
        ("+ torch.compile", dict(fused_adam=True, fused_soft=True, direct=True, compile=True)),
        ("+ block sampling", dict(fused_adam=True, fused_soft=True, direct=True, compile=True, block=True)),
        ("+ C++ wrapper", dict(fused_adam=True, fused_soft=True, direct=True, compile=True, block=True,
                               cpp_wrapper=True)),
        ("+ FusedAdamStep (project)", dict(fused_adam=True, fused_soft=True, direct=True, compile=True, block=True,
                                           cpp_wrapper=True, short_adam=True)),
    ]
    # Build every variant first (Dynamo keeps one compiled graph per set of compile options, so
    # each variant runs its own), then time them in turn within each repeat.
    steps, first_call = {"plain_torchrl": _plain_loop(rb)}, {}
    for name, kw in levers:
        t0 = time.perf_counter()
        steps[name] = _lever_loop(rb, **kw)
        steps[name]()  # the first call compiles
        first_call[name] = time.perf_counter() - t0
    # Training runs at the config's torch threads (1: README, Performance); the levers above run
    # at the machine's 2. Both ends again at 1 thread, so that the headline has its reference.
    threads = TrainConfig().threads
    steps[f"plain_torchrl, {threads} thread"] = _at_threads(steps["plain_torchrl"], threads)
    steps[f"project, {threads} thread"] = _at_threads(steps["+ FusedAdamStep (project)"], threads)
    results = _rates(steps)
    for name, t in first_call.items():
        results[name]["first_call_s"] = t
    _training(1.0, episodes=50)  # warm the compile caches
    results["training_utd_1"] = _training(1.0)
    results["training_utd_default"] = _training(TrainConfig().agent.utd)
    print(f"{'variant':32s} {'updates/s':>10s} {'ms/update':>10s}")
    for name in steps:
        r = results[name]
        print(f"{name:32s} {r['updates_per_s']:10.0f} {r['ms_per_update']:10.3f}")
    headline = {}
    for label, project, plain in (("as training runs it", f"project, {threads} thread", f"plain_torchrl, {threads} thread"),
                                  (f"at {torch.get_num_threads()} threads", "+ FusedAdamStep (project)", "plain_torchrl")):
        best, ref = results[project]["updates_per_s"], results[plain]["updates_per_s"]
        headline[label] = {"variant": project, "updates_per_s": best, "plain_torchrl_updates_per_s": ref,
                           "speedup_vs_plain": best / ref, "meets_target": best >= 1000.0}
        print(f"project {label}: {best:.0f}/s, {best / ref:.2f}x plain TorchRL at the same threads; "
              f"target >= 1000/s: {verdict(best, 1000, True)}")
    results["target_updates_per_s"] = 1000.0
    results["headline"] = headline
    for k in ("training_utd_1", "training_utd_default"):
        r = results[k]
        print(f"{k}: utd {r['utd']}, {r['threads']} thread(s), {r['frames_per_s']:.0f} frames/s, "
              f"{r['updates_per_s']:.0f} updates/s ({r['episodes']} episodes in {r['wall_s']:.1f} s)")
    write_results("train_throughput", results)
    return results


if __name__ == "__main__":
    main()
